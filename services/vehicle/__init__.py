"""The vehicle bridge: MAVLink autopilot <-> bus (``asv run vehicle``).

``telemetry`` (MAVLink messages → state, odom and status values), ``failsafe`` (thrust
timeout → neutral, link watchdog), ``acks`` (COMMAND_ACK tracking), ``mixing`` (thrust <->
RC PWM), ``jumps`` (positions the boat cannot have reached) — all pure; ``signing``
(MAVLink 2 signing: key files, the codec both the bridge and the simulator's autopilot
use); ``link`` (the pymavlink connection, bound and peer-filtered on UDP, and its
``common.device_link`` state machine), ``node`` (the service); ``bridge`` re-exports them
for older importers.
"""
