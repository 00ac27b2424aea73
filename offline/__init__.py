"""Offline tools, apart from what the boat runs (DESIGN "Layout"): perception training,
label audit and datasets (``offline.perception``), thrust-gain calibration
(``offline.controller``), the dashboard's base-map tiles (``offline.tiles``: ``asv tiles
build|fetch``) and the brute-force PCCTP oracle the solver is tested against
(``offline.oracle``). Installed with the ``offline`` extra; nothing onboard imports it."""
