"""The mapper: camera waterline + sonar → rolling local occupancy grid (``map/occupancy``).

The paper's Sec. "Sensor Fusion with Local Occupancy Grid". Functional core (no Zenoh):
:mod:`.grid` (rolling log-odds layers), :mod:`.raytrace` (vectorised ray tracing),
:mod:`.fusion` (sum, median, depth-dependent dilation, uint8 encoding), :mod:`.poses`
(odometry history), :mod:`.mapper` (the whole update); :mod:`.node` wires the topics and
:mod:`.cli` is ``asv map snapshot``.
"""
