"""The sonar service: Ping360 obstacle detection and Ping1D depth (``asv run sonar``).

``angles`` (gradians CW ↔ boat radians CCW, the scanned sector), ``detect`` (per-ping
detection, pure numpy), ``persistence`` (the successive-scan filter), ``pipeline``
(``process_ping``: both for one ping, the ``sonar/obstacles`` message, dead reckoning),
``device`` (brping Ping360 / Ping1D links, URL parsing), ``node`` (the service).
"""
