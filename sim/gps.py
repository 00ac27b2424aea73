"""GNSS receiver error model: per-axis first-order Gauss–Markov horizontal error.

A consumer-grade GNSS fix on a small boat is not white noise around the truth:
its error wanders slowly (multipath, ionosphere, satellite geometry), with a
correlation time of tens of seconds to minutes. This module models the
horizontal error of each ENU axis as an independent first-order Gauss–Markov
(exponentially correlated) process

    e(t) = sigma(t) * z(t),   dz = -z / tau dt + sqrt(2 / tau) dW,

where ``z`` is a unit-variance stationary process. Stepping ``dt`` uses the
exact discretisation

    z_{k+1} = a z_k + sqrt(1 - a^2) w_k,   a = exp(-dt / tau),   w_k ~ N(0, 1),

so the stationary variance of ``e`` is ``sigma^2`` and its autocorrelation is
``exp(-|lag| / tau)`` for any step size (no Euler bias).

Environment changes (tree cover near the shore, a bridge) are passed by the
caller on every step as the current ``sigma_m`` / ``hdop``. Because ``sigma``
multiplies a unit process, a change takes effect at once (the next fix is
scaled by the new sigma) while the error keeps its temporal correlation; a
real receiver degrades within a few seconds, so this is a simplification in
the pessimistic direction.

During an ``outage`` (no fix) the reading has ``fix_ok = False``, ``fix_type
= 1`` (MAVLink GPS_FIX_TYPE_NO_FIX: receiver present, no fix) and no position
(``east_m``/``north_m`` are ``None``); the hidden error process keeps evolving,
so after reacquisition the error is correctly decorrelated from the one
before the outage. Vertical error, velocity error and fix latency are not
modelled.

``estimate_gauss_markov`` recovers (variance, tau) from a series (sample
variance; tau from the lag-1 autocorrelation), for tests and calibration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

GPS_FIX_TYPE_NO_FIX = 1
GPS_FIX_TYPE_3D_FIX = 3
NO_FIX_HDOP = 99.99


@dataclass(frozen=True)
class GpsReading:
    """One receiver output. ``east_m``/``north_m``: error to add to the true ENU position."""

    fix_ok: bool
    fix_type: int
    east_m: float | None
    north_m: float | None
    hdop: float
    satellites: int


class GaussMarkovGps:
    """Horizontal GNSS error generator (see module docstring).

    ``sigma_m``: per-axis standard deviation (m); ``tau_s``: correlation time
    (s); ``hdop``/``satellites``: defaults reported with a fix; ``seed``: numpy
    ``default_rng`` seed (same seed, same errors).
    """

    def __init__(
        self,
        sigma_m: float = 1.5,
        tau_s: float = 60.0,
        hdop: float = 0.8,
        satellites: int = 12,
        seed: int | None = 0,
    ) -> None:
        _check_positive("sigma_m", sigma_m, allow_zero=True)
        _check_positive("tau_s", tau_s)
        self.sigma_m = float(sigma_m)
        self.tau_s = float(tau_s)
        self.hdop = float(hdop)
        self.satellites = int(satellites)
        self._rng = np.random.default_rng(seed)
        # start in the stationary distribution (no warm-up transient)
        self._z = self._rng.standard_normal(2)

    @property
    def error_enu(self) -> tuple[float, float]:
        """The current (hidden) error (east, north) in metres, even during an outage."""
        return float(self.sigma_m * self._z[0]), float(self.sigma_m * self._z[1])

    def step(
        self,
        dt: float,
        *,
        sigma_m: float | None = None,
        hdop: float | None = None,
        satellites: int | None = None,
        outage: bool = False,
    ) -> GpsReading:
        """Advance ``dt`` seconds and return the reading.

        ``sigma_m``/``hdop``/``satellites`` given here replace the current
        values from now on (tree cover: pass them every step); ``outage=True``
        gives a no-fix reading for this step.
        """
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"GaussMarkovGps.step: dt must be finite and >= 0, got {dt}")
        if sigma_m is not None:
            _check_positive("sigma_m", sigma_m, allow_zero=True)
            self.sigma_m = float(sigma_m)
        if hdop is not None:
            self.hdop = float(hdop)
        if satellites is not None:
            self.satellites = int(satellites)
        if dt > 0:
            a = math.exp(-dt / self.tau_s)
            self._z = a * self._z + math.sqrt(max(0.0, 1.0 - a * a)) * self._rng.standard_normal(2)
        if outage:
            return GpsReading(
                fix_ok=False,
                fix_type=GPS_FIX_TYPE_NO_FIX,
                east_m=None,
                north_m=None,
                hdop=NO_FIX_HDOP,
                satellites=min(self.satellites, 3),
            )
        e, n = self.error_enu
        return GpsReading(
            fix_ok=True,
            fix_type=GPS_FIX_TYPE_3D_FIX,
            east_m=e,
            north_m=n,
            hdop=self.hdop,
            satellites=self.satellites,
        )


def estimate_gauss_markov(series: ArrayLike, dt: float) -> tuple[float, float]:
    """(variance, tau_s) of a sampled first-order Gauss–Markov series.

    Variance: sample variance about the mean. tau: ``-dt / ln(r1)`` with ``r1``
    the lag-1 sample autocorrelation (``inf`` when ``r1 >= 1``, ``0`` when
    ``r1 <= 0``).
    """
    x = np.asarray(series, float).ravel()
    if x.size < 3:
        raise ValueError("estimate_gauss_markov: need at least 3 samples")
    x = x - x.mean()
    var = float(np.mean(x * x))
    if var == 0.0:
        return 0.0, math.inf
    r1 = float(np.mean(x[1:] * x[:-1]) / var)
    if r1 >= 1.0:
        return var, math.inf
    if r1 <= 0.0:
        return var, 0.0
    return var, -dt / math.log(r1)


def _check_positive(name: str, v: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise ValueError(
            f"GaussMarkovGps: {name} must be finite and {'>=' if allow_zero else '>'} 0"
        )
