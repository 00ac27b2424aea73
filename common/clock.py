"""Shared mission clock: ``now()``, ``sleep()`` and ``Rate`` in clock seconds.

DESIGN "Frames, units, time": ``ASV_TIME_SCALE=N`` (default 1) runs every
process N times faster on the shared epoch ``ASV_EPOCH`` (wall-clock Unix
seconds, set by the supervisor for all its children). Clock time is

    now = epoch + (wall - epoch) * scale

so at scale 1 it is plain Unix time, and every process given the same
(scale, epoch) agrees on it. A process given a scale other than 1 without an
epoch refuses to start (``ClockError``), because its clock would disagree with
every other process's.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

ENV_SCALE = "ASV_TIME_SCALE"
ENV_EPOCH = "ASV_EPOCH"


class ClockError(RuntimeError):
    """The clock's environment is inconsistent (e.g. a time scale without an epoch)."""


@dataclass(frozen=True)
class ClockConfig:
    """Time scale (clock seconds per wall second) and shared epoch (Unix s)."""

    scale: float = 1.0
    epoch: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.scale) or self.scale <= 0:
            raise ClockError(f"clock scale must be a finite number > 0, got {self.scale}")
        if not math.isfinite(self.epoch) or self.epoch < 0:
            raise ClockError(f"clock epoch must be finite Unix seconds >= 0, got {self.epoch}")


def config_from_env(env: dict[str, str] | os._Environ[str] | None = None) -> ClockConfig:
    """Parse ``ASV_TIME_SCALE`` / ``ASV_EPOCH``; raise ``ClockError`` with the reason."""
    env = os.environ if env is None else env
    raw_scale = env.get(ENV_SCALE, "").strip()
    raw_epoch = env.get(ENV_EPOCH, "").strip()
    try:
        scale = float(raw_scale) if raw_scale else 1.0
    except ValueError as e:
        raise ClockError(f"{ENV_SCALE}={raw_scale!r} is not a number") from e
    if not math.isfinite(scale) or scale <= 0:
        raise ClockError(f"{ENV_SCALE}={raw_scale!r} must be a finite number > 0")
    epoch = 0.0
    if raw_epoch:
        try:
            epoch = float(raw_epoch)
        except ValueError as e:
            raise ClockError(f"{ENV_EPOCH}={raw_epoch!r} is not a number (Unix seconds)") from e
        if not math.isfinite(epoch) or epoch < 0:
            raise ClockError(f"{ENV_EPOCH}={raw_epoch!r} must be finite Unix seconds >= 0")
    elif scale != 1.0:
        raise ClockError(
            f"{ENV_SCALE}={raw_scale} given without {ENV_EPOCH}: every process must share "
            f"one epoch (the supervisor `asv up` sets it; or export {ENV_EPOCH}=$(date +%s))"
        )
    return ClockConfig(scale=scale, epoch=epoch)


_lock = threading.Lock()
_config: ClockConfig | None = None


def configure(config: ClockConfig | None = None) -> ClockConfig:
    """Set the process clock (``None``: from the environment). Returns the config in force."""
    global _config
    with _lock:
        _config = config_from_env() if config is None else config
        return _config


def current() -> ClockConfig:
    """The clock config in force (read from the environment on first use)."""
    cfg = _config
    return cfg if cfg is not None else configure()


def scale() -> float:
    """Clock seconds per wall second."""
    return current().scale


def now() -> float:
    """Clock time in seconds (Unix time at scale 1)."""
    cfg = current()
    wall = time.time()
    if cfg.scale == 1.0:
        return wall
    return cfg.epoch + (wall - cfg.epoch) * cfg.scale


def monotonic() -> float:
    """Monotonic clock seconds (for intervals), scaled like ``now``."""
    return time.monotonic() * current().scale


def to_wall(dt: float) -> float:
    """A clock-seconds interval in wall seconds."""
    return dt / current().scale


def sleep(dt: float) -> None:
    """Sleep ``dt`` clock seconds (``dt / scale`` wall seconds); ``dt <= 0`` returns at once."""
    if dt > 0:
        time.sleep(to_wall(dt))


class Rate:
    """Keeps a loop at ``hz`` clock-Hz and measures the rate actually achieved.

    ``sleep()`` waits until the next period boundary; when the loop overran,
    it skips the missed periods instead of bursting to catch up (stale work is
    dropped, DESIGN "Frames, units, time"). ``achieved_hz`` is an exponential
    average of the measured rate in clock Hz.
    """

    def __init__(self, hz: float, smoothing: float = 0.2) -> None:
        if not math.isfinite(hz) or hz <= 0:
            raise ValueError(f"Rate: hz must be finite and > 0, got {hz}")
        self.hz = hz
        self.period = 1.0 / hz
        self._alpha = smoothing
        self._next = monotonic() + self.period
        self._last: float | None = None
        self.achieved_hz = 0.0
        self.overruns = 0

    def tick(self) -> None:
        """Record one loop iteration (updates ``achieved_hz``) without sleeping."""
        t = monotonic()
        if self._last is not None and t > self._last:
            inst = 1.0 / (t - self._last)
            a = self._alpha if self.achieved_hz else 1.0
            self.achieved_hz += a * (inst - self.achieved_hz)
        self._last = t

    def remaining(self) -> float:
        """Clock seconds until the next period boundary (negative when late)."""
        return self._next - monotonic()

    def sleep(self, wait: Callable[[float], object] | None = None) -> None:
        """Sleep to the next period boundary, then count the iteration.

        ``wait(wall_seconds)`` replaces ``time.sleep`` (e.g. ``Event.wait`` so a
        stop request interrupts the sleep).
        """
        left = self.remaining()
        if left > 0:
            (wait or time.sleep)(to_wall(left))
            self._next += self.period
        else:
            self.overruns += 1
            missed = math.floor(-left / self.period) + 1
            self._next += missed * self.period
        self.tick()
