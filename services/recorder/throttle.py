"""Which camera frames the recorder keeps whole (pure: no Zenoh, no files).

Camera streams are the bulk of the bus (DESIGN: ``camera/left``, ``camera/right`` JPEG and
``camera/depth`` float16 at 5 Hz). The recorder keeps every frame's metadata but the
pixels of at most ``image_hz`` frames per second per camera key (``depth_hz`` for
``camera/depth``; 0 = never). Every other key is always kept whole.

Rate rule: time is cut into slots of ``1/hz`` seconds (of the clock the caller passes,
``common.clock`` seconds in the recorder, so the simulator's time scale applies); the first
frame of a slot is kept whole, provided at least half a slot has passed since the last
kept one (so jitter around a slot boundary never keeps two frames in a row). A 5 Hz stream
throttled at 1 Hz keeps one frame per second on average, never two within half a second.
A clock going backwards (a restarted simulator) starts the key afresh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from services.recorder.mcapfile import FRAME_KEYS

Decision = Literal["full", "meta"]
DEPTH_KEY = "camera/depth"


@dataclass
class Throttle:
    """Per-key keep/meta decisions. ``image_hz``: whole ``camera/left``/``camera/right``
    frames per second per key; ``depth_hz``: whole ``camera/depth`` frames per second
    (0 = metadata only). Both >= 0 (0: never whole)."""

    image_hz: float = 1.0
    depth_hz: float = 0.0
    _last: dict[str, tuple[int, float]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for name in ("image_hz", "depth_hz"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")

    def rate_for(self, suffix: str) -> float | None:
        """The whole-frame rate (Hz) of a throttled key suffix, None for other keys."""
        if suffix not in FRAME_KEYS:
            return None
        return self.depth_hz if suffix == DEPTH_KEY else self.image_hz

    def decide(self, suffix: str, t_s: float) -> Decision:
        """``"full"`` to record the payload of the message on ``suffix`` received at clock
        ``t_s`` seconds, ``"meta"`` to record only its ``<suffix>/meta`` record."""
        hz = self.rate_for(suffix)
        if hz is None:
            return "full"
        if hz <= 0:
            return "meta"
        slot = math.floor(t_s * hz)
        last = self._last.get(suffix)
        if last is not None:
            last_slot, last_t = last
            if t_s >= last_t and (slot <= last_slot or (t_s - last_t) * hz < 0.5):
                return "meta"
        self._last[suffix] = (slot, t_s)
        return "full"
