"""The convex programme of one time scaling in the phase plane (:class:`PhasePlane`), for
:mod:`host.timing`: the path's stations (:class:`Stations`) and the solver.

Each round is solved by a log-barrier Newton method (Boyd & Vandenberghe, *Convex Optimization*,
§11.3) on the N − 1 unknowns b_1..b_{N−1}: every term couples neighbouring stations only, so the
Hessians are tridiagonal, and the deadline ``T(b) ≤ T_max``, where it binds, is an equality whose
multiplier is solved for with b (a rank-one term): each Newton step costs O(N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host.errors import TrajectoryError
from protocol.robot import Robot

__all__ = ["END_INTERVALS", "MOVING", "PhasePlane", "Rows", "Stations", "pairs", "solve_tridiagonal"]

MOVING = 1e-6  # |q'| (rad per rad of s) below which a joint does not move along a stretch of path
END_INTERVALS = 4  # intervals next to either end where every one of CHECKED_AT is imposed (host.timing)


@dataclass(frozen=True, slots=True)
class Stations:
    """The path's geometry and dynamics at N + 1 stations and N interval midpoints."""

    s: np.ndarray  # the stations along the path (N + 1,), denser towards both ends
    ds: np.ndarray  # interval lengths (N,)
    dq: np.ndarray  # q' at stations (N + 1, 2)
    ddq: np.ndarray  # q'' at stations
    mid_q: np.ndarray  # q at midpoints (N, 2)
    mid_dq: np.ndarray
    m: np.ndarray  # τ per unit s̈ at midpoints (N, 2)
    c: np.ndarray  # τ per unit ṡ²
    g: np.ndarray  # gravity torque
    within: tuple[tuple[float, np.ndarray, np.ndarray], ...]  # (u, q', q'') at s_k + u·Δs, (N, 2)


def solve_tridiagonal(diag: np.ndarray, off: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve the symmetric tridiagonal system (``diag``, ``off``) for the columns of ``rhs`` (Thomas'
    algorithm without pivoting: the matrices here are positive definite). A Python loop: for the
    ~100 unknowns here it beats LAPACK, whose threads contend on a shared machine."""
    d, o = diag.tolist(), off.tolist()
    single = rhs.ndim == 1
    cols = [rhs.tolist()] if single else [c.tolist() for c in rhs.T]
    n = len(d)
    c = [0.0] * n
    m = d[0]
    for col in cols:
        col[0] /= m
    for i in range(1, n):
        c[i - 1] = o[i - 1] / m
        m = d[i] - o[i - 1] * c[i - 1]
        for col in cols:
            col[i] = (col[i] - o[i - 1] * col[i - 1]) / m
    for i in range(n - 2, -1, -1):
        for col in cols:
            col[i] -= c[i] * col[i + 1]
    return np.array(cols[0]) if single else np.array(cols).T


def pairs(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Per-interval terms on (b_k, b_{k+1}) summed per station."""
    out = np.zeros(len(first) + 1)
    out[:-1] += first
    out[1:] += second
    return out


@dataclass(frozen=True, slots=True)
class Rows:
    """Linear constraints ``p·b_k + q·b_{k+1} ≤ h`` on pairs of neighbouring stations ``k``."""

    k: np.ndarray
    p: np.ndarray
    q: np.ndarray
    h: np.ndarray

    def slack(self, b: np.ndarray) -> np.ndarray:
        return np.asarray(self.h - self.p * b[self.k] - self.q * b[self.k + 1])


class PhasePlane:
    """The convex programme of one time scaling, in b = ṡ² at the stations (b_0 = b_N = 0), with a
    log-barrier Newton method (Boyd & Vandenberghe, *Convex Optimization*, §11.3) whose Hessians are
    tridiagonal plus one rank-one term (the deadline), solved in O(N).

    Energy of interval k: ``Δt·Σ_j ρ·(W1·x² + W2·x·√(x² + δ²)) + Σ_j κ_j·(A1·x + A2·√(x² + δ²))``
    with ``x = sgn(q')·τ`` (positive while the motor drives), ``W1, W2 = (1/η² ± η²)/2`` (copper
    weight 1/η² driving, η² back-driven; 1/η² both ways for a joint at rest) and
    ``A1, A2 = (1/η ± η)/2``: the gearbox law with its kink at zero torque smoothed over δ, which
    keeps both terms convex (their second derivatives stay ≥ 2ρη² and ≥ 0)."""

    def __init__(self, robot: Robot, st: Stations, *, vmax: float, amax: float, t_max: float) -> None:
        a = robot.actuator
        self.n = n = len(st.m)
        self.ds = ds = st.ds
        self.t_max = t_max
        eta = a.efficiency
        self.rho = a.resistance_ohm / (a.gear_ratio * a.torque_constant_nm_per_a) ** 2
        # per joint and interval, shape (2, N): τ = α·b_k + β·b_{k+1} + γ
        self.alpha = (-st.m / (2 * ds[:, None]) + st.c / 2).T
        self.beta = (st.m / (2 * ds[:, None]) + st.c / 2).T
        self.sigma = np.where(st.mid_dq >= 0, 1.0, -1.0).T
        self.moving = (np.abs(st.mid_dq) > MOVING).T
        self.kappa = (
            a.back_emf_v_s_per_rad / a.torque_constant_nm_per_a * np.abs(st.mid_dq.T) * ds * self.moving
        )
        self.a1, self.a2 = (1 / eta + eta) / 2, (1 / eta - eta) / 2
        w_back = np.where(self.moving, eta**2, 1 / eta**2)  # copper weight back-driven; at rest 1/η²
        self.w_mean, self.w_half = (1 / eta**2 + w_back) / 2, (1 / eta**2 - w_back) / 2
        self.delta = 2e-4  # N·m: the width over which the gearbox's kink at zero torque is smoothed
        self.gravity = st.g.T
        self.gamma = self.gravity.copy()
        self.penalty = np.zeros(n + 1)  # linear cost on b (the majorised hold term), per station
        k = np.arange(n)
        rows_k, rows_p, rows_q, rows_h = [], [], [], []

        def add(kk: np.ndarray, p: np.ndarray, q: np.ndarray, h: np.ndarray) -> None:
            rows_k.append(kk)
            rows_p.append(p)
            rows_q.append(q)
            rows_h.append(h)

        inner = np.arange(1, n)
        add(inner, -np.ones(n - 1), np.zeros(n - 1), np.zeros(n - 1))  # b > 0
        ends = (k < END_INTERVALS) | (k >= n - END_INTERVALS)
        for u, dq, ddq in st.within:
            # b(u) = (1 − u)·b_k + u·b_{k+1} ≤ (v / |q'|)², and
            # ±(q'·(b_{k+1} − b_k)/(2Δs) + q''·b(u)) ≤ a_max, at s_k + u·Δs: at every point in the
            # intervals next to the ends, at every other one elsewhere
            at = np.flatnonzero(ends if round(u * 8) % 2 else np.ones(n, dtype=bool))
            speed = np.max(np.abs(dq[at]), axis=1)
            if u < 1.0:
                add(
                    at,
                    np.full(len(at), 1.0 - u),
                    np.full(len(at), u),
                    vmax**2 / np.maximum(speed, MOVING) ** 2,
                )
            for j in range(2):
                for sign in (1.0, -1.0):
                    p = sign * (-dq[at, j] / (2 * ds[at]) + (1.0 - u) * ddq[at, j])
                    q = sign * (dq[at, j] / (2 * ds[at]) + u * ddq[at, j])
                    add(at, p, q, np.full(len(at), amax))
        rk, rp, rq = np.concatenate(rows_k), np.concatenate(rows_p), np.concatenate(rows_q)
        # a coefficient on a fixed end station (b_0, b_N) is dropped: those b are 0
        rp = np.where(rk == 0, 0.0, rp)
        rq = np.where(rk + 1 == n, 0.0, rq)
        self.rows = Rows(rk, rp, rq, np.concatenate(rows_h))
        self._pp, self._qq, self._pq = rp * rp, rq * rq, rp * rq
        rho, d2 = self.rho, self.delta**2
        self._const = {  # the products _derivatives needs, fixed for this programme
            "d_w1": 2 * rho * self.sigma * self.w_mean,
            "d_w2": rho * self.sigma * self.w_half,
            "dd_w1": 2 * rho * self.w_mean,
            "dd_w2": rho * self.w_half,
            "d_l1": self.kappa * self.sigma * self.a1,
            "d_l2": self.kappa * self.sigma * self.a2,
            "dd_l": self.kappa * self.a2 * d2,
            "aa": self.alpha * self.alpha,
            "bb": self.beta * self.beta,
            "ab": self.alpha * self.beta,
        }
        self.fastest_s = math.inf

    # --- the objective ----------------------------------------------------------------------------

    def set_friction(self, torque: np.ndarray) -> None:
        """Friction torques (N, 2) at the midpoints, held fixed in a solve."""
        self.gamma = self.gravity + torque.T

    def _torques(self, b: np.ndarray) -> np.ndarray:
        return np.asarray(self.alpha * b[:-1] + self.beta * b[1:] + self.gamma)

    def energy(self, b: np.ndarray) -> float:
        """The modelled motion energy (without the board's draw) plus the linear penalty (J)."""
        tau = self._torques(b)
        x = self.sigma * tau
        hyp = np.sqrt(x * x + self.delta**2)
        root = np.sqrt(b)
        dt = 2 * self.ds / (root[:-1] + root[1:])
        each = self.w_mean * x * x + self.w_half * x * hyp
        work = self.kappa * (self.a1 * x + self.a2 * hyp)
        return float(self.rho * (dt @ (each[0] + each[1])) + work.sum() + self.penalty @ b)

    def time(self, b: np.ndarray) -> float:
        root = np.sqrt(b)
        return float(np.sum(2 * self.ds / (root[:-1] + root[1:])))

    def _derivatives(
        self, b: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Gradient and tridiagonal Hessian (diag, off) over all N + 1 stations of the energy (with
        the linear penalty) and of the duration T."""
        c = self._const
        ds = self.ds
        x = self.sigma * self._torques(b)
        xx = x * x
        hyp2 = xx + self.delta**2
        hyp = np.sqrt(hyp2)
        inv_hyp = 1 / hyp
        inv_hyp3 = inv_hyp / hyp2
        each = self.w_mean * xx + self.w_half * x * hyp
        copper = self.rho * (each[0] + each[1])
        d_w = c["d_w1"] * x + c["d_w2"] * (hyp + xx * inv_hyp)  # ∂copper/∂τ_j
        dd_w = c["dd_w1"] + c["dd_w2"] * x * (2 * xx + 3 * self.delta**2) * inv_hyp3
        d_l = c["d_l1"] + c["d_l2"] * x * inv_hyp
        dd_l = c["dd_l"] * inv_hyp3
        # derivatives of Δt = 2Δs/(√b_k + √b_{k+1}); at a station at rest (b = 0, an end) they are
        # not needed (that b is not a variable) and set to 0
        root = np.sqrt(b)
        inv_r = np.divide(1.0, root, out=np.zeros_like(root), where=root > 0)
        i0, i1 = inv_r[:-1], inv_r[1:]
        inv_u = 1 / (root[:-1] + root[1:])
        dt = 2 * ds * inv_u
        ds_u2 = ds * inv_u * inv_u
        ds_u3 = ds_u2 * inv_u
        dt0, dt1 = -ds_u2 * i0, -ds_u2 * i1
        dt00 = ds_u3 * i0 * i0 + 0.5 * ds_u2 * i0 * i0 * i0
        dt11 = ds_u3 * i1 * i1 + 0.5 * ds_u2 * i1 * i1 * i1
        dt01 = ds_u3 * i0 * i1
        al, be = self.alpha, self.beta
        wa2, wb2 = d_w * al, d_w * be
        wa, wb = wa2[0] + wa2[1], wb2[0] + wb2[1]
        la, lb = d_l * al, d_l * be
        curv = dt * dd_w + dd_l
        caa, cbb, cab = curv * c["aa"], curv * c["bb"], curv * c["ab"]
        g0 = dt0 * copper + dt * wa + la[0] + la[1]
        g1 = dt1 * copper + dt * wb + lb[0] + lb[1]
        h00 = dt00 * copper + 2 * dt0 * wa + caa[0] + caa[1]
        h11 = dt11 * copper + 2 * dt1 * wb + cbb[0] + cbb[1]
        h01 = dt01 * copper + dt0 * wb + dt1 * wa + cab[0] + cab[1]
        grad = pairs(g0, g1) + self.penalty
        return grad, pairs(h00, h11), h01, pairs(dt0, dt1), pairs(dt00, dt11), dt01

    def _barrier(self, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """−Σ log(slack) of the linear constraints: value, gradient, Hessian (diag, off)."""
        rows, n = self.rows, self.n + 1
        slack = rows.slack(b)
        inv = 1 / slack
        inv2 = inv * inv
        grad = np.bincount(rows.k, rows.p * inv, n) + np.bincount(rows.k + 1, rows.q * inv, n)
        diag = np.bincount(rows.k, self._pp * inv2, n) + np.bincount(rows.k + 1, self._qq * inv2, n)
        off = np.bincount(rows.k, self._pq * inv2, n - 1)
        return -float(np.sum(np.log(slack))), grad, diag, off

    def _feasible(self, b: np.ndarray) -> bool:
        return bool((b[1:-1] > 0).all() and (self.rows.slack(b) > 0).all())

    def _merit(self, b: np.ndarray, t: float) -> float:
        """t·energy + barrier (inf outside the constraints)."""
        if not self._feasible(b):
            return math.inf
        return t * self.energy(b) - float(np.sum(np.log(self.rows.slack(b))))

    # --- solving ----------------------------------------------------------------------------------

    def start(self) -> np.ndarray:
        """A b strictly inside the linear constraints: the fastest profile the limits allow
        (forward and backward passes over the constraints of each interval), slowed to lie inside
        them and, where it can, inside the deadline; its duration is kept as ``fastest_s``."""
        n, rows = self.n, self.rows
        by_k = [np.flatnonzero(rows.k == k) for k in range(n)]
        # a ceiling per station: the speed at which the motion can go on at a constant ṡ through
        # both intervals around it (then neither pass below can get stuck)
        steady = (rows.p + rows.q > 0) & (rows.h > 0)
        constant = np.full(n, np.inf)
        np.minimum.at(constant, rows.k[steady], rows.h[steady] / (rows.p + rows.q)[steady])
        ceiling = np.minimum(np.concatenate([[np.inf], constant]), np.concatenate([constant, [np.inf]]))
        forward = np.zeros(n + 1)
        for k in range(n - 1):
            r = by_k[k]
            q, up = rows.q[r], rows.q[r] > 0
            rest = rows.h[r] - rows.p[r] * forward[k]
            bound = float(np.min(rest[up] / q[up])) if np.any(up) else np.inf
            forward[k + 1] = max(0.0, min(bound, ceiling[k + 1]))
        backward = np.zeros(n + 1)
        for k in range(n - 1, 0, -1):
            r = by_k[k]
            p, up = rows.p[r], rows.p[r] > 0
            rest = rows.h[r] - rows.q[r] * backward[k + 1]
            bound = float(np.min(rest[up] / p[up])) if np.any(up) else np.inf
            backward[k] = max(0.0, min(bound, ceiling[k]))
        fastest = np.minimum(forward, backward)
        fastest[0] = fastest[-1] = 0.0
        # where a pass got stuck (a station the limits leave no speed at, as discretised), creep
        floor = 1e-6 * max(float(np.max(fastest)), 1e-9)
        stuck = bool(np.any(fastest[1:-1] < floor))
        fastest[1:-1] = np.maximum(fastest[1:-1], floor)
        load = (rows.p * fastest[rows.k] + rows.q * fastest[rows.k + 1]) / np.where(rows.h > 0, rows.h, 1.0)
        scale = 1.0 / max(1.0, float(np.max(np.where(rows.h > 0, load, 0.0))))
        self.fastest_s = t_fast = self.time(fastest * scale)
        if t_fast >= self.t_max:
            if not stuck and self.time(fastest) > self.t_max * 1.001:  # about the fastest there is
                raise TrajectoryError(
                    f"this path needs {t_fast:.3f} s under the limits, more than the "
                    f"{self.t_max:.3f} s available",
                    setting="deadline",
                )
            return fastest * scale * (1 - 1e-3)  # the barrier's deadline stage will tell
        lowest = (t_fast / self.t_max) ** 2 * scale  # slower than this misses the deadline
        return fastest * (0.5 * (lowest + scale * (1 - 1e-3)))

    def solve(
        self, b: np.ndarray, *, lam: float = 0.0, t0: float = 1e7, t_end: float = 1e9, factor: float = 100.0
    ) -> tuple[np.ndarray, float, int]:
        """Minimise the energy from ``b`` (strictly inside the linear constraints) by the barrier
        method, its parameter t from ``t0`` to ``t_end`` by ``factor``, arriving by ``t_max``;
        returns b, the deadline's multiplier (J/s, scaled by t_end) and the Newton steps taken.

        The deadline is first taken to bind, as an equality ``T(b) = t_max`` whose multiplier is
        solved for alongside b (Newton's method for equality constraints from an infeasible start,
        B&V §10.3); a stage that ends with a negative multiplier frees it, and a free stage that
        ends late binds it again. Raises :class:`TrajectoryError` if the deadline is not met."""
        t, steps = t0, 0
        deadline = True
        while True:
            if deadline:
                b, lam, used = self._stage_deadline(b, t, lam)
                if lam < 0:
                    deadline, lam = False, 0.0
                    b, more = self._stage_free(b, t)
                    used += more
            else:
                b, used = self._stage_free(b, t)
                if self.time(b) > self.t_max:
                    deadline = True
                    b, lam, more = self._stage_deadline(b, t, 0.0)
                    used += more
            steps += used
            if t >= t_end:
                if self.time(b) > self.t_max * (1 + 1e-6):
                    raise TrajectoryError(
                        f"this path cannot arrive within {self.t_max:.3f} s under the limits "
                        f"(the fastest timing found takes {min(self.fastest_s, self.time(b)):.3f} s)",
                        setting="deadline",
                    )
                return b, lam / t, steps
            lam *= factor if t * factor <= t_end else t_end / t
            t = min(t * factor, t_end)

    def _stage_free(self, b: np.ndarray, t: float) -> tuple[np.ndarray, int]:
        """Newton's method on t·energy + barrier from ``b``."""
        inner = slice(1, -1)
        for steps in range(1, 81):
            g_e, d_e, o_e = self._derivatives(b)[:3]
            _, g_b, d_b, o_b = self._barrier(b)
            grad = (t * g_e + g_b)[inner]
            step = solve_tridiagonal((t * d_e + d_b)[inner], (t * o_e + o_b)[1:-1], -grad)
            decrement = -float(grad @ step)
            if decrement / 2 <= max(1e-10 * t, 1e-9):  # within 1e-10 J of this stage's optimum
                return b, steps
            value = self._merit(b, t)
            size = 1.0
            while size > 1e-12:
                trial = b.copy()
                trial[inner] += size * step
                if self._merit(trial, t) <= value - 0.25 * size * decrement:
                    b = trial
                    break
                size *= 0.5
            else:
                return b, steps
        return b, steps

    def _residual(self, b: np.ndarray, lam: float, t: float) -> tuple[float, tuple[np.ndarray, ...]]:
        """The KKT residual's norm of the deadline-bound stage, and the derivatives it came from."""
        terms = self._derivatives(b)
        _, g_b, d_b, o_b = self._barrier(b)
        r_b = (t * terms[0] + g_b + lam * terms[3])[1:-1]
        r_t = self.time(b) - self.t_max
        return math.hypot(float(np.linalg.norm(r_b)), r_t * t), (*terms, g_b, d_b, o_b, r_b, np.array([r_t]))

    def _stage_deadline(self, b: np.ndarray, t: float, lam: float) -> tuple[np.ndarray, float, int]:
        """Newton's method on t·energy + barrier subject to T(b) = t_max, from ``b`` and ``lam``."""
        inner = slice(1, -1)
        norm, terms = self._residual(b, lam, t)
        for steps in range(1, 41):
            _, d_e, o_e, g_t, d_t, o_t, _, d_b, o_b, r_b, r_t = terms
            weight = max(lam, 0.0)
            gt = g_t[inner]
            sol = solve_tridiagonal(
                (t * d_e + d_b + weight * d_t)[inner],
                (t * o_e + o_b + weight * o_t)[1:-1],
                np.column_stack([-r_b, gt]),
            )
            x, y = sol[:, 0], sol[:, 1]
            d_lam = float(gt @ x + r_t[0]) / float(gt @ y)
            step = x - d_lam * y
            if float(-(r_b @ step)) / 2 <= max(1e-10 * t, 1e-9) and abs(float(r_t[0])) < 1e-9:
                return b, lam, steps
            size = 1.0
            while size > 1e-12:
                trial = b.copy()
                trial[inner] += size * step
                if self._feasible(trial):
                    new_norm, new_terms = self._residual(trial, lam + size * d_lam, t)
                    if new_norm <= (1 - 0.01 * size) * norm:
                        b, lam, norm, terms = trial, lam + size * d_lam, new_norm, new_terms
                        break
                size *= 0.5
            else:
                return b, lam, steps
        return b, lam, steps
