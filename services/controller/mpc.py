"""Least-squares MPC for path tracking, planar SE(2) case, solved with OSQP.

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Local Path Tracking and Control" (an MPC on the
unicycle model tracking the local path; the planar SE(2) case), solved with OSQP
(Stellato, Banjac, Goulart, Bemporad, Boyd, "OSQP: an operator splitting solver for
quadratic programs", Mathematical Programming Computation 12, 2020).

Model: the kinematic unicycle ``dx/dt = v cos(yaw)``, ``dy/dt = v sin(yaw)``,
``dyaw/dt = omega``, discretised with the explicit midpoint rule (RK2) over ``h``::

    yaw_m     = yaw_k + h omega_k / 2
    x_{k+1}   = x_k + h v_k cos(yaw_m)
    y_{k+1}   = y_k + h v_k sin(yaw_m)
    yaw_{k+1} = yaw_k + h omega_k

Decision variables ``z = [s_1 .. s_K, u_0 .. u_{K-1}]``, ``s_k = (x, y, yaw)`` and
``u_k = (v, omega)``: ``n = 5 K`` (200 for K = 40). The dynamics are linearised about a
nominal trajectory ``(s̄_k, ū_k)`` with the exact Jacobians of the discrete map,
``s_{k+1} = A_k s_k + B_k u_k + c_k``, and imposed as equality constraints; the measured
state ``s_0`` is a constant. Nominal trajectory: on the first call (or after
:meth:`MpcController.reset`) the reference with its reference controls; afterwards the
previous solution's controls shifted by one step (the last repeated) rolled out from the
measured state (the previous predicted trajectory, re-anchored at the measurement).

Cost (``sum`` over the horizon; ``r_k`` the reference state, ``u_ref_k`` its controls)::

    sum_k (s_k - r_k)^T Q_k (s_k - r_k)         Q = diag(q_pos, q_pos, q_yaw)
  + sum_k (u_k - u_ref_k)^T R (u_k - u_ref_k)   R = diag(r_v, r_omega)
  + sum_k (u_k - u_{k-1})^T S (u_k - u_{k-1})   S = diag(s_dv, s_domega)

``Q_K`` is ``terminal_factor`` x ``Q``; the effort is taken about the reference controls
(so it does not fight the speed reference); ``u_{-1}`` is the command applied last.

The heading error is handled across +-pi by unwrapping: the reference yaws are made
continuous starting within pi of the current yaw, and the model's yaw is continuous.
Positions are solved relative to the boat (the origin moved to ``(x_0, y_0)``) so OSQP's
absolute tolerances mean the same everywhere on the lake.

Constraints (``m = 7 K`` rows): 3 K dynamics equalities; 2 K boxes ``v_min <= v <= v_max``,
``|omega| <= omega_max`` (``solve(v_max=...)`` lowers the speed bound for one solve: station
keeping); 2 K rate limits ``|u_k - u_{k-1}| <= (a_max h, alpha_max h)``,
the first one relative to the previously applied command.

The cost Hessian ``P`` is constant; each cycle only ``q``, ``l``, ``u`` and the values of
``A`` change. ``A``'s sparsity pattern is fixed at construction: every linearised entry
(including ones that may be 0, e.g. ``-h v sin(yaw)`` at yaw = 0) is stored explicitly,
and its values are rewritten in place with ``update(Ax=...)``. OSQP ``setup`` runs once.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from services.controller.reference import Reference

F64 = NDArray[np.float64]


@dataclass
class MpcConfig:
    """MPC horizon, weights, bounds and solver settings (TOML section ``[mpc]``)."""

    K: int = 40
    """Horizon steps."""
    h: float = 0.1
    """Step (s); the node runs at 1 / h Hz."""
    q_pos: float = 5.0
    """Weight on x and y error (1/m^2). 5, not more: a higher weight buys centimetres of
    cross-track with turn rate, whose differential thrust takes the room of the forward
    thrust (``bench/controller_track.py``: with 20, 0.5–0.6 m/s of 0.8 on the demo's legs)."""
    q_yaw: float = 2.0
    """Weight on (unwrapped) heading error (1/rad^2)."""
    terminal_factor: float = 3.0
    """Multiplier of the state weights at k = K."""
    r_v: float = 1.0
    """Weight on v - v_ref ((s/m)^2)."""
    r_omega: float = 0.5
    """Weight on omega - omega_ref ((s/rad)^2)."""
    s_dv: float = 20.0
    """Weight on the speed change per step."""
    s_domega: float = 20.0
    """Weight on the turn-rate change per step (20: see ``q_pos``)."""
    v_min: float = -0.3
    """Lowest speed (m/s; negative = astern)."""
    v_max: float = 1.2
    """Highest speed (m/s)."""
    omega_max: float = 0.8
    """Largest |omega| (rad/s)."""
    a_max: float = 0.6
    """Largest |dv/dt| (m/s^2): |v_k - v_{k-1}| <= a_max h."""
    alpha_max: float = 1.5
    """Largest |domega/dt| (rad/s^2): |omega_k - omega_{k-1}| <= alpha_max h."""
    stop_decel: float = 0.3
    """Deceleration of the reference at the path's end (m/s^2)."""
    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 2000
    time_limit_s: float = 0.0
    """OSQP time limit per solve (s); 0 = none."""


@dataclass
class MpcResult:
    """One MPC solve. ``v``, ``omega``: the first command (0, 0 when not ``ok``).
    ``states``: predicted K x 3 (x, y, yaw), k = 1..K (yaw unwrapped). ``controls``: K x 2.
    ``status``: OSQP's status text. ``solve_ms``: OSQP's own solve time; ``wall_ms``:
    the whole call (linearisation, update, solve). ``iterations``: ADMM iterations."""

    ok: bool
    v: float
    omega: float
    states: F64
    controls: F64
    status: str
    solve_ms: float
    wall_ms: float
    iterations: int
    objective: float = math.nan
    info: dict[str, float] = field(default_factory=dict)


_OK_STATUS = {osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE}


def rollout(s0: ArrayLike, controls: F64, h: float) -> F64:
    """States s_0..s_K ((K + 1) x 3) of the midpoint-discretised unicycle (vectorised)."""
    s0 = np.asarray(s0, float)
    v, w = controls[:, 0], controls[:, 1]
    yaw = s0[2] + np.concatenate(([0.0], np.cumsum(h * w)))
    ym = yaw[:-1] + 0.5 * h * w
    x = s0[0] + np.concatenate(([0.0], np.cumsum(h * v * np.cos(ym))))
    y = s0[1] + np.concatenate(([0.0], np.cumsum(h * v * np.sin(ym))))
    return np.column_stack((x, y, yaw))


def unwrap_near(yaws: ArrayLike, yaw0: float) -> F64:
    """``yaws`` made continuous, the first within pi of ``yaw0``."""
    y = np.asarray(yaws, float)
    d = np.diff(np.concatenate(([yaw0], y)))
    d = np.pi - np.mod(np.pi - d, 2.0 * np.pi)
    return yaw0 + np.cumsum(d)


class MpcController:
    """The tracking MPC; one OSQP problem set up at construction, updated every solve."""

    def __init__(self, cfg: MpcConfig | None = None) -> None:
        self.cfg = cfg = cfg if cfg is not None else MpcConfig()
        if cfg.K < 2 or cfg.h <= 0:
            raise ValueError("MPC needs K >= 2 and h > 0")
        if not (cfg.v_min <= 0.0 <= cfg.v_max) or cfg.omega_max <= 0:
            raise ValueError("MPC bounds must contain 0")
        K = cfg.K
        self.K = K
        self.nx = 3 * K
        self.n = 5 * K
        self.m = 7 * K
        self._build_P()
        self._build_A_pattern()
        self._build_bounds()
        self.setup_calls = 0
        self.solves = 0
        self._prev_u: F64 | None = None  # last solution's controls (K x 2)
        self.last_command = (0.0, 0.0)
        self._solver = osqp.OSQP()
        q0 = np.zeros(self.n)
        l0, u0 = self._l.copy(), self._u.copy()
        self._solver.setup(
            self.P,
            q0,
            self.A,
            l0,
            u0,
            warm_starting=True,
            polishing=False,
            verbose=False,
            eps_abs=cfg.eps_abs,
            eps_rel=cfg.eps_rel,
            max_iter=cfg.max_iter,
            check_termination=10,
            **({"time_limit": cfg.time_limit_s} if cfg.time_limit_s > 0 else {}),
        )
        self.setup_calls += 1

    # -- problem structure ---------------------------------------------------------
    def _iu(self, k: int, j: int) -> int:
        return self.nx + 2 * k + j

    def _build_P(self) -> None:
        c, K = self.cfg, self.K
        qs = np.tile([c.q_pos, c.q_pos, c.q_yaw], (K, 1))
        qs[-1] *= c.terminal_factor
        self._qs = qs  # K x 3 state weights
        rows, cols, vals = [], [], []
        diag_s = 2.0 * qs.ravel()
        rows += list(range(self.nx))
        cols += list(range(self.nx))
        vals += list(diag_s)
        for j, (r, s) in enumerate(((c.r_v, c.s_dv), (c.r_omega, c.s_domega))):
            for k in range(K):
                i = self._iu(k, j)
                # Rate terms: (u_k - u_{k-1})^2 for k = 0..K-1 (u_{-1} constant).
                n_rate = 2 if k < K - 1 else 1
                rows.append(i)
                cols.append(i)
                vals.append(2.0 * r + 2.0 * s * n_rate)
                if k + 1 < K:
                    rows.append(i)
                    cols.append(self._iu(k + 1, j))
                    vals.append(-2.0 * s)
        self.P = sp.csc_matrix((vals, (rows, cols)), shape=(self.n, self.n))
        self.P.sort_indices()
        self._R = np.array([c.r_v, c.r_omega])
        self._S = np.array([c.s_dv, c.s_domega])

    def _build_A_pattern(self) -> None:
        """Entries in a fixed order (segments filled vectorised), mapped to CSC slots."""
        K, nx = self.K, self.nx
        ks = np.arange(K)
        k1 = np.arange(1, K)
        xs = lambda k, j: 3 * (k - 1) + j  # noqa: E731 - column of s_k component j (k >= 1)
        us = lambda k, j: nx + 2 * k + j  # noqa: E731
        segs: list[tuple[np.ndarray, np.ndarray]] = []
        # dynamics rows 3k + j (the equation for s_{k+1})
        for j in range(3):
            segs.append((3 * ks + j, xs(ks + 1, j)))  # 0..2: +I on s_{k+1}
        for j in range(3):
            segs.append((3 * k1 + j, xs(k1, j)))  # 3..5: -1 on s_k (k >= 1)
        segs.append((3 * k1 + 0, xs(k1, 2)))  # 6: -dx+/dyaw
        segs.append((3 * k1 + 1, xs(k1, 2)))  # 7: -dy+/dyaw
        segs.append((3 * ks + 0, us(ks, 0)))  # 8: -dx+/dv
        segs.append((3 * ks + 0, us(ks, 1)))  # 9: -dx+/domega
        segs.append((3 * ks + 1, us(ks, 0)))  # 10: -dy+/dv
        segs.append((3 * ks + 1, us(ks, 1)))  # 11: -dy+/domega
        segs.append((3 * ks + 2, us(ks, 1)))  # 12: -dyaw+/domega
        # boxes: rows 3K + 2k + j
        for j in range(2):
            segs.append((3 * K + 2 * ks + j, us(ks, j)))  # 13, 14
        # rates: rows 5K + 2k + j
        for j in range(2):
            segs.append((5 * K + 2 * ks + j, us(ks, j)))  # 15, 16: +1 on u_k
        for j in range(2):
            segs.append((5 * K + 2 * k1 + j, us(k1 - 1, j)))  # 17, 18: -1 on u_{k-1}
        rows = np.concatenate([r for r, _ in segs])
        cols = np.concatenate([c for _, c in segs])
        self._seg_slices: list[slice] = []
        o = 0
        for r, _ in segs:
            self._seg_slices.append(slice(o, o + len(r)))
            o += len(r)
        nnz = len(rows)
        tag = np.arange(1, nnz + 1, dtype=float)
        A = sp.coo_matrix((tag, (rows, cols)), shape=(self.m, self.n)).tocsc()
        A.sort_indices()
        if A.nnz != nnz:
            raise AssertionError("duplicate entries in the MPC constraint pattern")
        self._perm = A.data.astype(np.int64) - 1  # CSC slot -> entry index
        self._vals = np.zeros(nnz)
        h = self.cfg.h
        const = {0: 1.0, 1: 1.0, 2: 1.0, 3: -1.0, 4: -1.0, 5: -1.0, 12: -h}
        for i in (13, 14, 15, 16):
            const[i] = 1.0
        for i in (17, 18):
            const[i] = -1.0
        for i, v in const.items():
            self._vals[self._seg_slices[i]] = v
        # Linearised entries get a nominal nonzero now; they are always present anyway.
        self._fill_linear(np.full(K, 0.5), np.full(K, 1.0), np.full(K, 0.1))
        A.data = self._vals[self._perm].copy()
        self.A = A

    def _fill_linear(self, yaw: F64, v: F64, w: F64) -> None:
        """Write the linearised Jacobian entries about nominal (yaw_k, v_k, omega_k)."""
        h = self.cfg.h
        ym = yaw + 0.5 * h * w
        c, s = np.cos(ym), np.sin(ym)
        sl = self._seg_slices
        self._vals[sl[6]] = (h * v * s)[1:]  # -(-h v sin ym)
        self._vals[sl[7]] = (-h * v * c)[1:]
        self._vals[sl[8]] = -h * c
        self._vals[sl[9]] = 0.5 * h * h * v * s
        self._vals[sl[10]] = -h * s
        self._vals[sl[11]] = -0.5 * h * h * v * c

    def _build_bounds(self) -> None:
        c, K = self.cfg, self.K
        self._l = np.zeros(self.m)
        self._u = np.zeros(self.m)
        self._l[3 * K : 5 * K] = np.tile([c.v_min, -c.omega_max], K)
        self._u[3 * K : 5 * K] = np.tile([c.v_max, c.omega_max], K)
        self._du = np.array([c.a_max * c.h, c.alpha_max * c.h])
        self._l[5 * K :] = np.tile(-self._du, K)
        self._u[5 * K :] = np.tile(self._du, K)

    @property
    def nnz_A(self) -> int:
        return int(self.A.nnz)

    @property
    def nnz_P(self) -> int:
        return int(self.P.nnz)

    # -- solving ---------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous solution (the next solve linearises about the reference)."""
        self._prev_u = None
        self.last_command = (0.0, 0.0)

    def solve(
        self,
        state: ArrayLike,
        ref: Reference,
        u_prev: ArrayLike | None = None,
        v_max: float | None = None,
    ) -> MpcResult:
        """One MPC step from the measured ``state`` (x, y, yaw) along ``ref``.

        ``u_prev``: the command applied last (v, omega), the origin of the first rate
        limit (clipped into the bounds); default: this controller's last command.
        ``v_max``: a lower speed bound (m/s) for this solve only (station keeping), in
        ``[0, cfg.v_max]``; default ``cfg.v_max``.
        """
        t0 = time.perf_counter()
        c, K, h = self.cfg, self.K, self.cfg.h
        v_hi = c.v_max if v_max is None else min(max(0.0, float(v_max)), c.v_max)
        x0, y0, yaw0 = (float(a) for a in np.asarray(state, float)[:3])
        if u_prev is None:
            u_prev = self.last_command
        up = np.asarray(u_prev, float).copy()
        up[0] = min(max(up[0], c.v_min), v_hi)
        up[1] = min(max(up[1], -c.omega_max), c.omega_max)

        # Reference in the boat-centred frame, yaws unwrapped near the current yaw.
        r = ref.states.copy()
        r[:, 0] -= x0
        r[:, 1] -= y0
        r[:, 2] = unwrap_near(ref.states[:, 2], yaw0)
        u_ref = ref.controls

        # Nominal trajectory.
        s0 = np.array([0.0, 0.0, yaw0])
        if self._prev_u is None:
            ub = u_ref.copy()
            sb = np.vstack((s0, r))
        else:
            ub = np.vstack((self._prev_u[1:], self._prev_u[-1:]))
            sb = rollout(s0, ub, h)
        self._fill_linear(sb[:-1, 2], ub[:, 0], ub[:, 1])
        Ax = self._vals[self._perm]

        # Equality right-hand sides: f(s̄_k, ū_k) - A_k s̄_k - B_k ū_k (k >= 1);
        # for k = 0 the A_0 s_0 term is known: f(s_0, ū_0) - B_0 ū_0.
        f = rollout_step(sb[:-1], ub, h)
        ym = sb[:-1, 2] + 0.5 * h * ub[:, 1]
        cm, sm = np.cos(ym), np.sin(ym)
        v, w = ub[:, 0], ub[:, 1]
        dxdyaw, dydyaw = -h * v * sm, h * v * cm
        Bu_x = h * cm * v - 0.5 * h * h * v * sm * w
        Bu_y = h * sm * v + 0.5 * h * h * v * cm * w
        Bu_yaw = h * w
        rhs = np.empty((K, 3))
        rhs[:, 0] = f[:, 0] - Bu_x
        rhs[:, 1] = f[:, 1] - Bu_y
        rhs[:, 2] = f[:, 2] - Bu_yaw
        rhs[1:, 0] -= sb[1:-1, 0] + dxdyaw[1:] * sb[1:-1, 2]
        rhs[1:, 1] -= sb[1:-1, 1] + dydyaw[1:] * sb[1:-1, 2]
        rhs[1:, 2] -= sb[1:-1, 2]
        lo, hi = self._l, self._u
        lo[: 3 * K] = hi[: 3 * K] = rhs.ravel()
        hi[3 * K : 5 * K : 2] = v_hi
        lo[5 * K : 5 * K + 2] = up - self._du
        hi[5 * K : 5 * K + 2] = up + self._du

        q = np.empty(self.n)
        q[: self.nx] = (-2.0 * self._qs * r).ravel()
        qu = -2.0 * self._R * u_ref
        qu[0] -= 2.0 * self._S * up
        q[self.nx :] = qu.ravel()

        self._solver.update(q=q, l=lo, u=hi, Ax=Ax)
        self._solver.warm_start(x=np.concatenate((sb[1:].ravel(), ub.ravel())))
        res = self._solver.solve(raise_error=False)
        self.solves += 1
        info = res.info
        ok = info.status_val in _OK_STATUS and res.x is not None and np.isfinite(res.x).all()
        wall_ms = (time.perf_counter() - t0) * 1e3
        solve_ms = float(info.solve_time) * 1e3
        if not ok:
            self.reset()
            return MpcResult(
                ok=False,
                v=0.0,
                omega=0.0,
                states=np.zeros((K, 3)),
                controls=np.zeros((K, 2)),
                status=str(info.status),
                solve_ms=solve_ms,
                wall_ms=wall_ms,
                iterations=int(info.iter),
            )
        z = np.asarray(res.x, float)
        U = z[self.nx :].reshape(K, 2).copy()
        # Guard against solver tolerance: the command is always inside the bounds.
        U[:, 0] = np.clip(U[:, 0], c.v_min, v_hi)
        U[:, 1] = np.clip(U[:, 1], -c.omega_max, c.omega_max)
        U[0] = np.clip(U[0], up - self._du, up + self._du)
        X = z[: self.nx].reshape(K, 3).copy()
        X[:, 0] += x0
        X[:, 1] += y0
        self._prev_u = U
        cmd = (float(U[0, 0]), float(U[0, 1]))
        self.last_command = cmd
        wall_ms = (time.perf_counter() - t0) * 1e3
        return MpcResult(
            ok=True,
            v=cmd[0],
            omega=cmd[1],
            states=X,
            controls=U,
            status=str(info.status),
            solve_ms=solve_ms,
            wall_ms=wall_ms,
            iterations=int(info.iter),
            objective=float(info.obj_val),
        )


def rollout_step(s: F64, u: F64, h: float) -> F64:
    """The midpoint map f(s_k, u_k) row by row (K x 3)."""
    ym = s[:, 2] + 0.5 * h * u[:, 1]
    return np.column_stack(
        (
            s[:, 0] + h * u[:, 0] * np.cos(ym),
            s[:, 1] + h * u[:, 0] * np.sin(ym),
            s[:, 2] + h * u[:, 1],
        )
    )
