"""The local planner (Lateral BIT* on OMPL): global path + occupancy grid → ``planner/local_path``.

The paper's Sec. "Local Path Tracking and Control". Functional core (no Zenoh):
:mod:`.curvilinear` (the (p, q) frame of the global path), :mod:`.collision` (clearance
field from the grid), :mod:`.lateral_bitstar` (OMPL's BITstar with the laterally weighted
metric), :mod:`.lattice` (the grid-Dijkstra reference), :mod:`.session` (when to plan and
what to publish), :mod:`.files` (the grid and path files); :mod:`.node` wires the topics
and :mod:`.cli` is ``asv planner plan``.
"""
