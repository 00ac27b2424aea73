"""The recorder: every message under ``asv/<vehicle>/**`` into MCAP logs (DESIGN "Files":
"Logs: MCAP (zstd), one channel per key, msgpack payloads as sent").

Functional core (no Zenoh session): :mod:`.mcapfile` (the file format: :class:`~.mcapfile.McapLog`
writes, :func:`~.mcapfile.iter_records` / :func:`~.mcapfile.info` read strictly or salvage),
:mod:`.throttle` (which camera frames keep their pixels); :mod:`.node` is ``asv run
recorder`` / ``asv record``.
"""
