"""The vehicle bridge: MAVLink autopilot <-> bus (``asv run vehicle``).

``mixing`` (thrust <-> RC PWM, pure), ``bridge`` (MAVLink parsing, failsafe, the
small ``MavLink`` connection wrapper), ``node`` (the service).
"""
