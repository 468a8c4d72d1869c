"""Path and timing refined together: the joint trajectory as one problem, warm-started from a motion.

:func:`host.optimal.optimal_motion` finds its motion on a path a grid planner drew (then rounded
and bent, :mod:`host.shaping`), timed optimally along it (:mod:`host.timing`): the timing is
optimal, the path is not (the grid's paths stop where their graph does; issue 19's move pays to dip
the elbow further than any of them). This module drops the path: it optimises the joint trajectory
``q(t)`` itself over ``[0, D]`` (D the motion's own duration less the two still samples that bring
it to rest: its timing chose when to arrive, within the deadline), as one problem over path and
timing together, warm-started from that motion (least squares on its samples):

- ``q(t)`` is a uniform cubic B-spline of each joint, knots every ~25 ms (at most
  :data:`MAX_SEGMENTS` intervals), clamped at both ends (``c_0 = c_2 = 3·q_0 − 2·c_1``: position
  fixed, velocity zero, the acceleration free); the unknowns are the other control points, so the
  problem has no equality constraints, and the velocity, acceleration and joint limits are linear
  in them;
- the objective is the supply energy of the motion, ``∫ Σ V·i dt`` (the board's draw and the hold
  at the goal are the same for every motion over the window), by two-point Gauss quadrature on
  every knot interval; the model is the host's (:mod:`host.energy`: the arm's terms of
  :mod:`protocol.arm`, friction, the gearbox law, the winding), its kinks smoothed for Newton's
  method: the gearbox law's switch (η driving, 1/η back-driven) on the sign of ``tanh(τ/δ)·ω`` and
  Coulomb friction's sign, over widths that narrow over the barrier's :data:`STAGES` (wide, the
  iterates can move far; the last near the model);
- velocity, acceleration, duty and current limits are imposed at each interval's knot and Gauss
  points and at the end, the velocity between them by the spline's hull (its derivative's control
  points), the joint limits at the knots; by a log barrier (Boyd & Vandenberghe, *Convex
  Optimization*, §11.3) where the warm start is strictly inside, by a quadratic penalty where its
  fit is not (a motion at its limits, fitted, overshoots them a little), the constraints' own
  curvature left out (Gauss–Newton);
- Newton's method on each stage: the torques' gradient and Hessian in (q, q̇, q̈) analytic, the
  drive's in (τ, ω) by central differences, chained to the control points (each point depends on
  four per joint: the Hessian is block-tridiagonal, solved by a block Cholesky factorisation),
  shifted by a multiple of the identity measured against the energy's own curvature where it is
  not positive definite; a backtracking line search that goes on past a full step where that pays.

The solver takes a fixed count of Newton steps at most (no time budget: the same inputs give the
same motion). The result is sampled at the trajectory's rate; :func:`refined_motion` returns it
only if its limits hold on the samples (velocity, acceleration, duty, current, joints) and the
exact model (:func:`host.energy.window_energy`) prices it below the motion it started from.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from host.energy import WindowEnergy, check_trajectory, window_energy
from host.errors import MotionInfeasibleError, TrajectoryError
from host.trajectory import Trajectory, from_positions
from protocol.arm import ArmParameters, coriolis_scale, planar_gravity, planar_mass
from protocol.robot import Robot

__all__ = ["KNOT_S", "Refined", "refined_motion"]

KNOT_S = 0.025  # the spline's knot spacing, about (s)
MAX_SEGMENTS = 80  # and wider on a long motion (the Newton steps cost in proportion)
# the barrier's stages: its parameter t (per joule), and the torque (N·m) and speed (rad/s) over
# which the gearbox's switch and Coulomb friction's sign are smoothed for the solver, narrowing
# from stage to stage (a wide smoothing lets Newton's method move far; the last is near the model)
STAGES = ((1e6, 1e-2, 0.5), (1e7, 3e-3, 0.15), (1e8, 1e-3, 0.05))
GEARBOX_WIDTH_NM, GEARBOX_SPEED_RAD_S = STAGES[0][1:]
BACK_SOFTNESS = 0.05  # the smooth max(0, ·) of the back-driven share
PENALTY_J = 1e4  # J per (excess over a limit, relative to the limit)², for the soft constraints
RESERVE = 2e-3  # fraction of the velocity, acceleration, duty and current limits kept back
STAGE_STEPS = 25  # Newton steps at most in each stage
DECREMENT_J = 1e-6  # a stage ends once its Newton decrement is within this
# the factor between the shifts tried: 1.5-2 find the least shift more closely and converge further
# from a far start (an elbow-first start on bench move #10: 0.2262 J in 75 steps against 0.2311),
# but cost more factorisations and, from the default's own start, gain nothing overall (measured)
SHIFT_STEP = 10.0
SHIFT_FROM = 1e-6  # the least shift of a Hessian that is not positive definite, of the energy's scale
# at most this many unknowns (a spline of ~20 intervals, the sequenced start's screen in
# host.optimal): one dense factorisation, cheaper than the block loop's Python at that size
DENSE_UNKNOWNS = 40
EXTRAPOLATE = 8.0  # the line search goes on up to this multiple of a Newton step where it pays
_GAUSS_U = (0.5 - math.sqrt(3) / 6, 0.5 + math.sqrt(3) / 6)
_GAUSS_W = (0.5, 0.5)
_DRIVE_STEPS = (1e-5, 1e-4)  # central differences in τ (N·m) and ω (rad/s)


@dataclass(frozen=True, slots=True, eq=False)
class Refined:
    """The refined motion (``trajectory``, its exact ``energy``), the Newton steps it took."""

    trajectory: Trajectory
    energy: WindowEnergy
    newton_steps: int


def _basis(u: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The uniform cubic B-spline's four weights at ``u`` in a segment, and their first and second
    derivatives in u."""
    b = np.array([(1 - u) ** 3, 3 * u**3 - 6 * u**2 + 4, -3 * u**3 + 3 * u**2 + 3 * u + 1, u**3]) / 6
    d = np.array([-3 * (1 - u) ** 2, 9 * u**2 - 12 * u, -9 * u**2 + 6 * u + 3, 3 * u**2]) / 6
    dd = np.array([6 * (1 - u), 18 * u - 12, -18 * u + 6, 6 * u]) / 6
    return b, d, dd


class _Spline:
    """The clamped uniform cubic B-spline over ``segments`` intervals of ``h`` seconds, and the
    points (each interval's knot and three Gauss points) where the problem is evaluated."""

    def __init__(self, segments: int, h: float, start: np.ndarray, goal: np.ndarray) -> None:
        self.segments, self.h = segments, h
        self.count = segments + 3  # control points c_0..c_{S+2}
        self.start, self.goal = start, goal
        us = (0.0, *_GAUSS_U)
        rows = [_basis(u) for u in us] * segments + [_basis(1.0)]  # and the last segment's end
        seg = np.append(np.repeat(np.arange(segments), len(us)), segments - 1)
        # then the velocity's control points (c_{k+1} − c_k)/h, k = 0..S+1, which bound it between
        # the points (a B-spline lies within the hull of its control points): "points" whose
        # velocity is one of them, where only the velocity limit is imposed
        hull = np.arange(self.count - 1)
        hull_seg = np.minimum(hull, segments - 1)
        diff = np.zeros((len(hull), 4))
        diff[np.arange(len(hull)), hull - hull_seg] = -1.0
        diff[np.arange(len(hull)), hull - hull_seg + 1] = 1.0
        b0 = _basis(0.0)
        self.points = len(rows)  # the points proper; the hull's follow
        self.index = np.append(seg, hull_seg)[:, None] + np.arange(4)  # (P, 4) control points
        self.wq = np.vstack([[r[0] for r in rows], np.tile(b0[0], (len(hull), 1))])
        self.wv = np.vstack([[r[1] for r in rows], diff]) / h
        self.wa = np.vstack([[r[2] for r in rows], np.tile(b0[2], (len(hull), 1))]) / h**2
        weights = np.append(np.tile(np.array([0.0, *_GAUSS_W]), segments), 0.0) * h  # quadrature (s)
        self.quad = np.append(weights, np.zeros(len(hull)))
        knots = np.append(np.tile(np.array([True, *[False] * len(_GAUSS_U)]), segments), True)
        self.knot = np.append(knots, np.zeros(len(hull), dtype=bool))
        # the unknowns: every control point but c_0, c_2 and their mirror images at the goal, which
        # follow from c_1 (c_0 = c_2 = 3·start − 2·c_1: the spline starts at rest at ``start``, its
        # acceleration free) and from c_{S+1}
        m = self.count
        self.free = np.array([1, *range(3, m - 3), m - 2])
        self.map = np.zeros((m, len(self.free)))  # c = const + map · unknowns (per joint)
        self.map[self.free, np.arange(len(self.free))] = 1.0
        self.map[[0, 2], 0] = -2.0
        self.map[[m - 3, m - 1], -1] = -2.0
        self.const = np.zeros((m, 2))
        self.const[[0, 2]] = 3 * start
        self.const[[m - 3, m - 1]] = 3 * goal
        # each control point is one unknown times a coefficient (plus a constant): which and how much
        self.var = np.zeros(m, dtype=int)
        self.var[self.free] = np.arange(len(self.free))
        self.var[[m - 3, m - 1]] = len(self.free) - 1
        self.coef = self.map[np.arange(m), self.var]
        # x_p = chain_p · (the unknowns of its four control points, both joints): (P, 6, 8)
        coef = self.coef[self.index]
        chain = np.zeros((len(self.index), 6, 4, 2))
        for j in range(2):
            chain[:, j, :, j] = self.wq * coef
            chain[:, 2 + j, :, j] = self.wv * coef
            chain[:, 4 + j, :, j] = self.wa * coef
        self.chain = chain.reshape(len(self.index), 6, 8)
        self.var_of = (self.var[self.index][:, :, None] * 2 + np.arange(2)).reshape(len(self.index), 8)
        size = 2 * len(self.free)
        self.pair_of = (self.var_of[:, :, None] * size + self.var_of[:, None, :]).reshape(-1)

    def controls(self, y: np.ndarray) -> np.ndarray:
        return np.asarray(self.const + self.map @ y.reshape(-1, 2))

    def states(self, y: np.ndarray) -> np.ndarray:
        """(P, 6): q1, q2, q̇1, q̇2, q̈1, q̈2 at every point."""
        local = self.controls(y)[self.index]  # (P, 4, 2)
        return np.concatenate(
            [np.einsum("pl,plj->pj", w, local) for w in (self.wq, self.wv, self.wa)], axis=1
        )

    def fit(self, t: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The unknowns whose spline fits positions ``q`` at times ``t`` best (least squares)."""
        x = np.clip(t / self.h, 0.0, self.segments - 1e-9)
        seg = np.minimum(x.astype(int), self.segments - 1)
        u = x - seg
        w = (
            np.column_stack([(1 - u) ** 3, 3 * u**3 - 6 * u**2 + 4, -3 * u**3 + 3 * u**2 + 3 * u + 1, u**3])
            / 6
        )
        a = np.zeros((len(t), self.count))
        np.add.at(a, (np.arange(len(t))[:, None], seg[:, None] + np.arange(4)), w)
        sol = np.linalg.lstsq(a @ self.map, q - a @ self.const, rcond=None)[0]
        return np.asarray(sol.reshape(-1))

    def sample(self, y: np.ndarray, rate_hz: float) -> np.ndarray:
        """Positions at ``rate_hz`` over the spline, with one still sample added at either end."""
        n = round(self.segments * self.h * rate_hz)
        x = np.arange(n + 1) / n * self.segments
        seg = np.minimum(x.astype(int), self.segments - 1)
        u = x - seg
        w = (
            np.column_stack([(1 - u) ** 3, 3 * u**3 - 6 * u**2 + 4, -3 * u**3 + 3 * u**2 + 3 * u + 1, u**3])
            / 6
        )
        c = self.controls(y)
        q = np.einsum("nl,nlj->nj", w, c[seg[:, None] + np.arange(4)])
        return np.vstack([q[:1], q, q[-1:]])


class _Model:
    """The smoothed power, duty and current at points x = (q1, q2, q̇1, q̇2, q̈1, q̈2), and their
    derivatives: the torques' in x analytically (the arm's terms of :mod:`protocol.arm`, whose
    mass matrix, Coriolis scale and gravity are trigonometric in q), the gearbox law's and the
    bridge's in (τ, ω) by central differences, joint by joint."""

    def __init__(self, robot: Robot) -> None:
        a = robot.actuator
        p = ArmParameters.of(robot, arm_only=True)
        self.eta = a.efficiency
        self.nkt = a.gear_ratio * a.torque_constant_nm_per_a
        self.emf = a.back_emf_v_s_per_rad * a.gear_ratio
        self.r = a.resistance_ohm
        self.vs = a.supply_v
        self.viscous, self.coulomb = a.viscous_nm_s_per_rad, a.coulomb_nm
        jr = a.reflected_inertia
        m11_0, m12_0, m22 = planar_mass(p, 0.0)
        m12_1 = planar_mass(p, 1.0)[1]
        self.m11, self.m12, self.m22 = m11_0 + jr, m12_0, m22 + jr
        self.b = m12_1 - m12_0  # m11 = m11_0 + 2b·cos θ2, m12 = m12_0 + b·cos θ2
        self.h = coriolis_scale(p, 1.0)  # h = this · sin θ2
        g1 = planar_gravity(p, 1.0, 0.0)[0]
        self.width_nm, self.speed = GEARBOX_WIDTH_NM, GEARBOX_SPEED_RAD_S  # the smoothing, per stage
        self.d = g1  # G1 = d·cos θ1 + e·cos(θ1 + θ2), G2 = e·cos(θ1 + θ2)
        self.e = planar_gravity(p, 0.0, 1.0)[1]

    def torque(self, x: np.ndarray) -> np.ndarray:
        """τ (n, 2) at the points alone (what the merit needs: :meth:`torques` gives the same τ)."""
        q1, q2, v1, v2, a1, a2 = x.T
        c2 = np.cos(q2)
        c1, c12 = np.cos(q1), np.cos(q1 + q2)
        b, d, e = self.b, self.d, self.e
        m11, m12, h = self.m11 + 2 * b * c2, self.m12 + b * c2, self.h * np.sin(q2)
        fr = self.viscous * x[:, 2:4] + self.coulomb * np.tanh(x[:, 2:4] / self.speed)
        cor1 = 2 * v1 * v2 + v2 * v2
        tau = np.empty((len(x), 2))
        tau[:, 0] = m11 * a1 + m12 * a2 - h * cor1 + d * c1 + e * c12 + fr[:, 0]
        tau[:, 1] = m12 * a1 + self.m22 * a2 + h * v1 * v1 + e * c12 + fr[:, 1]
        return tau

    def torques(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """τ (n, 2) at the points, its gradient in x (n, 2, 6) and Hessian (n, 2, 6, 6)."""
        q1, q2, v1, v2, a1, a2 = x.T
        c2, s2 = np.cos(q2), np.sin(q2)
        c1, s1 = np.cos(q1), np.sin(q1)
        c12, s12 = np.cos(q1 + q2), np.sin(q1 + q2)
        b, hh, d, e = self.b, self.h, self.d, self.e
        m12, h = self.m12 + b * c2, hh * s2
        m11 = self.m11 + 2 * b * c2
        th = np.tanh(x[:, 2:4] / self.speed)
        dfr = self.viscous + self.coulomb * (1 - th * th) / self.speed
        ddfr = -2 * self.coulomb * th * (1 - th * th) / self.speed**2
        cor1 = 2 * v1 * v2 + v2 * v2
        n = len(x)
        tau = self.torque(x)
        grad = np.zeros((n, 2, 6))
        grad[:, 0] = np.column_stack([
            -d * s1 - e * s12, -2 * b * s2 * a1 - b * s2 * a2 - hh * c2 * cor1 - e * s12,
            -2 * h * v2 + dfr[:, 0], -h * (2 * v1 + 2 * v2), m11, m12,
        ])  # fmt: skip
        grad[:, 1] = np.column_stack([
            -e * s12, -b * s2 * a1 + hh * c2 * v1 * v1 - e * s12, 2 * h * v1, dfr[:, 1],
            m12, np.full(n, self.m22),
        ])  # fmt: skip
        hess = np.zeros((n, 2, 6, 6))

        def put(j: int, i: int, k: int, value: np.ndarray) -> None:
            hess[:, j, i, k] = value
            hess[:, j, k, i] = value

        put(0, 0, 0, -d * c1 - e * c12)
        put(0, 0, 1, -e * c12)
        put(0, 1, 1, -2 * b * c2 * a1 - b * c2 * a2 + hh * s2 * cor1 - e * c12)
        put(0, 1, 2, -hh * c2 * 2 * v2)
        put(0, 1, 3, -hh * c2 * (2 * v1 + 2 * v2))
        put(0, 1, 4, -2 * b * s2)
        put(0, 1, 5, -b * s2)
        put(0, 2, 2, ddfr[:, 0])
        put(0, 2, 3, -2 * h)
        put(0, 3, 3, -2 * h)
        put(1, 0, 0, -e * c12)
        put(1, 0, 1, -e * c12)
        put(1, 1, 1, -b * c2 * a1 - hh * s2 * v1 * v1 - e * c12)
        put(1, 1, 2, 2 * hh * c2 * v1)
        put(1, 1, 4, -b * s2)
        put(1, 2, 2, 2 * h)
        put(1, 3, 3, ddfr[:, 1])
        return tau, grad, hess

    def _drive(self, tau: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The power (V·i) and current of each joint at torques ``tau`` and speeds ``v``."""
        w = -np.tanh(np.tanh(tau / self.width_nm) * v / self.speed)
        back = 0.5 * (w + np.sqrt(w * w + BACK_SOFTNESS**2))
        current = tau / (self.nkt * (self.eta + (1 / self.eta - self.eta) * back))
        return (self.r * current + self.emf * v) * current, current

    def values(self, x: np.ndarray) -> np.ndarray:
        """(n, 5): power (W, without the board's draw), duty of each joint, current of each (A)."""
        tau = self.torque(x)
        v = x[:, 2:4]
        power, current = self._drive(tau, v)
        out = np.empty((len(x), 5))
        out[:, 0] = power.sum(axis=1)
        out[:, 1:3] = (self.r * current + self.emf * v) / self.vs
        out[:, 3:5] = current
        return out

    def derivatives(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At each point: the values (n, 5), their gradients (n, 5, 6) and the power's Hessian
        (n, 6, 6)."""
        tau, dtau, ddtau = self.torques(x)
        v = x[:, 2:4]
        st, sv = _DRIVE_STEPS
        shifts = [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]
        f = [self._drive(tau + i * st, v + k * sv) for i, k in shifts]
        p = [x[0] for x in f]
        i0, (ip, im), (iq, iw) = f[0][1], (f[1][1], f[2][1]), (f[3][1], f[4][1])
        p_t, p_v = (p[1] - p[2]) / (2 * st), (p[3] - p[4]) / (2 * sv)
        p_tt, p_vv = (p[1] + p[2] - 2 * p[0]) / st**2, (p[3] + p[4] - 2 * p[0]) / sv**2
        p_tv = (p[5] - p[6] - p[7] + p[8]) / (4 * st * sv)
        i_t, i_v = (ip - im) / (2 * st), (iq - iw) / (2 * sv)
        n = len(x)
        ev = np.zeros((2, 6))
        ev[0, 2] = ev[1, 3] = 1.0
        grads = np.zeros((n, 5, 6))
        hess = np.zeros((n, 6, 6))
        for j in range(2):
            dt, e = dtau[:, j], ev[j]
            grads[:, 0] += p_t[:, j, None] * dt + p_v[:, j, None] * e
            di = i_t[:, j, None] * dt + i_v[:, j, None] * e
            grads[:, 3 + j] = di
            grads[:, 1 + j] = (self.r * di + self.emf * e) / self.vs
            cross = dt[:, :, None] * e[None, None, :]
            hess += (
                p_tt[:, j, None, None] * (dt[:, :, None] * dt[:, None, :])
                + p_t[:, j, None, None] * ddtau[:, j]
                + p_tv[:, j, None, None] * (cross + cross.transpose(0, 2, 1))
                + p_vv[:, j, None, None] * np.outer(e, e)
            )
        out = np.empty((n, 5))
        out[:, 0] = p[0].sum(axis=1)
        out[:, 1:3] = (self.r * i0 + self.emf * v) / self.vs
        out[:, 3:5] = i0
        return out, grads, hess


@dataclass(slots=True)
class _Problem:
    """The problem on the spline's unknowns: constraints ``g(x_p) ≤ limit`` at every point, by a log
    barrier where the warm start keeps them strictly, by a quadratic penalty where it does not
    (``soft``; the barrier needs a start strictly inside, and the spline's fit of a motion at its
    limits overshoots them a little: the penalty brings those points back within the reserve)."""

    spline: _Spline
    model: _Model
    limits: np.ndarray  # (P, 20), the limits less the reserve (inf where none is imposed)
    signs: np.ndarray  # (20,) ±1 of each constraint's quantity
    which: np.ndarray  # (20,) the quantity each constrains: 0..5 a state, 6..9 duty and current
    soft: np.ndarray  # (P, 20): penalised, not barred
    hard: np.ndarray  # (P, 20): barred
    shift: list[float] = dataclasses.field(default_factory=lambda: [0.0])  # the Hessian's last shift
    seen: tuple[np.ndarray | None, np.ndarray | None] = (None, None)  # the last merit's y and g
    # the last merit's y, its (t, smoothing) and its value: the line search starts where the last
    # one ended (the same arrays), until a constraint is hardened or the stage changes
    valued: tuple[np.ndarray | None, tuple[float, float, float], float] = (None, (0.0, 0.0, 0.0), 0.0)

    def constraints(self, x: np.ndarray, values: np.ndarray) -> np.ndarray:
        quantities = np.concatenate([x, values[:, 1:5]], axis=1)  # (P, 10)
        return np.asarray(quantities[:, self.which] * self.signs)

    def _scaled_excess(self, g: np.ndarray) -> np.ndarray:
        """Each soft constraint's excess over its limit, relative to the limit (0 within it)."""
        scale = np.where(self.soft, np.maximum(np.abs(self.limits), 1.0), 1.0)
        return np.asarray(np.where(self.soft, np.maximum(g - self.limits, 0.0), 0.0) / scale)

    def _values(self, x: np.ndarray) -> np.ndarray:
        """The model's values at the points proper; zeros at the hull's, where only the velocity
        is constrained."""
        out = np.zeros((len(x), 5))
        out[: self.spline.points] = self.model.values(x[: self.spline.points])
        return out

    def merit(self, y: np.ndarray, t: float) -> float:
        key = (t, self.model.width_nm, self.model.speed)
        if self.valued[0] is y and self.valued[1] == key:
            return self.valued[2]
        x = self.spline.states(y)
        values = self._values(x)
        g = self.constraints(x, values)
        self.seen = (y, g)
        slack = np.where(self.hard, self.limits - g, 1.0)
        if not np.all(slack > 0):
            value = math.inf
        else:
            excess = self._scaled_excess(g)
            penalty = PENALTY_J * float(np.sum(excess * excess))
            value = float(t * (self.spline.quad @ values[:, 0] + penalty) - np.sum(np.log(slack)))
        self.valued = (y, key, value)
        return value

    def harden(self, y: np.ndarray) -> None:
        """Every soft constraint ``y`` keeps strictly barred from now on: the barrier holds it."""
        if not self.soft.any():
            return
        if self.seen[0] is y:
            g = self.seen[1]
        else:
            x = self.spline.states(y)
            g = self.constraints(x, self._values(x))
        inside = self.soft & (g < self.limits - _room(self.limits))
        if inside.any():
            self.soft = self.soft & ~inside
            self.hard = self.hard | inside
            self.valued = (None, (0.0, 0.0, 0.0), 0.0)

    def energy(self, y: np.ndarray) -> float:
        return float(self.spline.quad @ self._values(self.spline.states(y))[:, 0])

    def newton(self, y: np.ndarray, t: float) -> tuple[np.ndarray, float]:
        """The Newton step of t·(energy + penalty) + barrier at ``y`` and its decrement."""
        sp = self.spline
        x = sp.states(y)
        n = sp.points
        values, grads, hess = np.zeros((len(x), 5)), np.zeros((len(x), 5, 6)), np.zeros((len(x), 6, 6))
        values[:n], grads[:n], hess[:n] = self.model.derivatives(x[:n])
        g = self.constraints(x, values)
        # the constrained quantities' gradients in x: unit vectors for the states, differences else
        qgrad = np.concatenate([np.broadcast_to(np.eye(6), (len(x), 6, 6)), grads[:, 1:5]], axis=1)
        cg = qgrad[:, self.which] * self.signs[None, :, None]  # (P, 20, 6)
        scale = np.where(self.soft, np.maximum(np.abs(self.limits), 1.0), 1.0)
        excess = self._scaled_excess(g)
        inv = np.where(self.hard, 1 / np.where(self.hard, self.limits - g, 1.0), 0.0)
        first = inv + t * PENALTY_J * 2 * excess / scale  # d(barrier + penalty)/dg
        # the penalty's curvature also where a soft constraint is near its limit, not yet beyond:
        # a step that would cross it sees it coming
        near = self.soft & (g > self.limits - 0.01 * scale)
        second = inv * inv + t * PENALTY_J * 2 * near / (scale * scale)
        quad = sp.quad
        g_x = t * quad[:, None] * grads[:, 0] + np.einsum("pc,pcx->px", first, cg)
        cgt = cg.transpose(0, 2, 1)
        h_energy = t * quad[:, None, None] * hess
        h_x = h_energy + (cgt * second[:, None, :]) @ cg
        lp = sp.chain
        g_loc = np.einsum("px,pxk->pk", g_x, lp)
        h_loc = lp.transpose(0, 2, 1) @ (h_x @ lp)
        size = 2 * len(sp.free)
        grad = np.bincount(sp.var_of.reshape(-1), g_loc.reshape(-1), size)
        h = np.bincount(sp.pair_of, h_loc.reshape(-1), size * size).reshape(size, size)
        # the scale of the energy's own curvature, which a shift of the Hessian is measured against
        # (the barrier's and the penalty's, far larger near a limit, are positive already)
        energy_diag = np.bincount(
            sp.var_of.reshape(-1), np.einsum("pxl,pxl->pl", lp, h_energy @ lp).reshape(-1), size
        )
        curvature = float(np.mean(np.abs(energy_diag))) or 1.0
        step = _solve_positive(h, -grad, self.shift, curvature)
        return step, float(-(grad @ step))


def _solve_positive(
    h: np.ndarray, rhs: np.ndarray, last: list[float], scale: float, block: int = 8
) -> np.ndarray:
    """``h⁻¹·rhs`` for ``h`` symmetric and banded (nothing beyond ``block`` − 1 diagonals either side
    of the main one: block-tridiagonal in blocks of ``block``), shifted by the least multiple of the
    identity (from :data:`SHIFT_FROM` of ``scale`` up, by tens; ``last``: the shift the last solve needed,
    updated, from a tenth of which this one starts) that makes it positive definite: a block
    Cholesky factorisation (LAPACK's threads contend on a shared machine over the whole matrix,
    and the band is narrow)."""
    n = len(h)
    if n <= DENSE_UNKNOWNS:
        return _solve_dense(h, rhs, last, scale)
    nb = -(-n // block)
    full = np.eye(nb * block)
    full[:n, :n] = h
    rhs_full = np.zeros(nb * block)
    rhs_full[:n] = rhs
    shift = 0.0 if last[0] <= SHIFT_FROM * scale else last[0] / SHIFT_STEP
    while True:
        factor = _block_cholesky(full + shift * np.eye(nb * block), block)
        if factor is not None:
            break
        shift = SHIFT_FROM * scale if shift == 0.0 else SHIFT_STEP * shift
    last[0] = shift
    diag, below = factor
    z: list[np.ndarray] = []
    for i in range(nb):  # forward: L z = rhs
        r = rhs_full[i * block : (i + 1) * block]
        if i:
            r = r - below[i - 1] @ z[-1]
        z.append(np.linalg.solve(diag[i], r))
    x: list[np.ndarray] = [z[-1]] * nb
    for i in range(nb - 1, -1, -1):  # back: Lᵀ x = z
        r = z[i] if i == nb - 1 else z[i] - below[i].T @ x[i + 1]
        x[i] = np.linalg.solve(diag[i].T, r)
    return np.concatenate(x)[:n]


def _solve_dense(h: np.ndarray, rhs: np.ndarray, last: list[float], scale: float) -> np.ndarray:
    """:func:`_solve_positive` for a small ``h`` (a coarse spline's): one Cholesky factorisation of
    the whole, shifted as that shifts it."""
    eye = np.eye(len(h))
    shift = 0.0 if last[0] <= SHIFT_FROM * scale else last[0] / SHIFT_STEP
    while True:
        try:
            low = np.linalg.cholesky(h + shift * eye)
            break
        except np.linalg.LinAlgError:
            shift = SHIFT_FROM * scale if shift == 0.0 else SHIFT_STEP * shift
    last[0] = shift
    return np.asarray(np.linalg.solve(low.T, np.linalg.solve(low, rhs)))


def _block_cholesky(h: np.ndarray, block: int) -> tuple[list[np.ndarray], list[np.ndarray]] | None:
    """The Cholesky factor of block-tridiagonal ``h``: its diagonal blocks and those below them, or
    ``None`` where ``h`` is not positive definite."""
    nb = len(h) // block
    diag: list[np.ndarray] = []
    below: list[np.ndarray] = []
    for i in range(nb):
        here = slice(i * block, (i + 1) * block)
        a = h[here, here] if not i else h[here, here] - below[-1] @ below[-1].T
        try:
            low = np.linalg.cholesky(a)
        except np.linalg.LinAlgError:
            return None
        diag.append(low)
        if i + 1 < nb:
            below.append(np.linalg.solve(low, h[(i + 1) * block : (i + 2) * block, here].T).T)
    return diag, below


def _room(limits: np.ndarray) -> np.ndarray:
    """How far inside its limit a constraint must be for the barrier to hold it."""
    return np.asarray(np.abs(np.where(np.isfinite(limits), limits, 0.0)) * 1e-4 + 1e-9)


def _problem(robot: Robot, spline: _Spline, y0: np.ndarray, acceleration_limit: float) -> _Problem:
    """The constraints at every point, soft where the warm start ``y0`` is not strictly inside them
    (the samples are checked at the end against the limits themselves)."""
    a, lim = robot.actuator, robot.limits
    keep = 1 - RESERVE
    which, signs, caps = [], [], []
    for quantity, cap in (
        (2, lim.velocity_rad_s), (3, lim.velocity_rad_s), (4, acceleration_limit), (5, acceleration_limit),
        (6, a.max_duty), (7, a.max_duty), (8, a.current_limit_a), (9, a.current_limit_a),
    ):  # fmt: skip
        for sign in (1.0, -1.0):
            which.append(quantity)
            signs.append(sign)
            limit = np.full(len(spline.knot), cap * keep)
            if quantity not in (2, 3):
                limit[spline.points :] = np.inf  # the hull's "points" bound the velocity only
            caps.append(limit)
    for j, (lo, hi) in enumerate((lim.theta1_deg, lim.theta2_deg)):
        for sign, bound in ((1.0, math.radians(hi)), (-1.0, -math.radians(lo))):
            which.append(j)
            signs.append(sign)
            caps.append(np.where(spline.knot, bound, np.inf))
    limits = np.column_stack(caps)
    none = np.zeros_like(limits, dtype=bool)
    problem = _Problem(spline, _Model(robot), limits, np.array(signs), np.array(which), none, none)
    x = spline.states(y0)
    g = problem.constraints(x, problem.model.values(x))
    imposed = np.isfinite(limits)
    problem.soft = imposed & (g >= limits - _room(limits))
    problem.hard = imposed & ~problem.soft
    return problem


def refined_motion(
    robot: Robot,
    start: Trajectory,
    *,
    acceleration_limit: float,
    deadline_s: float,
    window_s: float,
    segments: int | None = None,
    stages: tuple[tuple[float, float, float], ...] = STAGES,
    stage_steps: int = STAGE_STEPS,
) -> Refined | None:
    """``start`` (a motion arriving by ``deadline_s``) refined in path and timing together for the
    least supply energy over ``window_s`` under the velocity limit, ``acceleration_limit``, the
    duty and current limits and the joint limits, arriving by the deadline; ``None`` if the
    refinement does not find a motion the exact model prices below ``start``, or one whose samples
    keep every limit.
    The spline has ``segments`` intervals (default: knots every :data:`KNOT_S`, at most
    :data:`MAX_SEGMENTS`); the solver takes at most ``stage_steps`` Newton steps in each of its
    ``stages`` (a count, not a time: the same inputs give the same motion however loaded the
    machine)."""
    rate = start.rate_hz
    # the motion arrives when ``start`` does (its timing chose when, within the deadline): its two
    # still samples, and the moving part between them
    duration = min(start.duration_s, math.floor(round(deadline_s * rate, 6)) / rate) - 2 / rate
    if duration <= 0:
        return None
    if segments is None:
        segments = min(MAX_SEGMENTS, max(12, math.ceil(duration / KNOT_S)))
    p0, p1 = start.q[0], start.q[-1]
    spline = _Spline(segments, duration / segments, p0, p1)
    moving = start.q[1:-1]
    t = np.arange(len(moving)) / rate
    t_fit = np.linspace(0.0, duration, 8 * segments + 1)
    q_fit = np.column_stack([np.interp(t_fit, t, moving[:, j], right=p1[j]) for j in range(2)])
    y = spline.fit(t_fit, q_fit)
    problem = _problem(robot, spline, y, acceleration_limit)
    y, steps = _barrier(problem, y, stages, stage_steps)
    try:
        traj = from_positions(
            spline.sample(y, rate), rate_hz=rate, velocity_limit=start.velocity_limit,
            acceleration_limit=acceleration_limit,
        )  # fmt: skip
        check_trajectory(robot, traj)
    except (TrajectoryError, MotionInfeasibleError):
        return None
    lim = robot.limits
    deg = np.degrees(traj.q)
    if not (
        np.all(deg[:, 0] >= lim.theta1_deg[0] - 1e-9) and np.all(deg[:, 0] <= lim.theta1_deg[1] + 1e-9)
        and np.all(deg[:, 1] >= lim.theta2_deg[0] - 1e-9) and np.all(deg[:, 1] <= lim.theta2_deg[1] + 1e-9)
    ):  # fmt: skip
        return None
    energy = window_energy(robot, traj, window_s)
    if energy.supply_j >= window_energy(robot, start, window_s).supply_j:
        return None
    return Refined(traj, energy, steps)


def _line_search(
    problem: _Problem, y: np.ndarray, step: np.ndarray, decrement: float, t: float
) -> np.ndarray | None:
    """``y`` moved along ``step``: backtracking from the full step until the merit falls enough, or
    where the full step does, on by doublings while it falls further (where the problem is not
    convex the shifted Newton step is short); ``None`` if no step falls enough."""
    value = problem.merit(y, t)
    size = 1.0
    while size > 1e-6:
        merit = problem.merit(y + size * step, t)
        if merit <= value - 0.25 * size * decrement:
            break
        size *= 0.5
    else:
        return None
    moved = y + size * step
    # a full step that falls further than its quadratic model says (by decrement/2): the problem
    # is not convex there and the shifted Newton step short; go on while the merit falls
    while size == 1.0 or 1.0 < size < EXTRAPOLATE:
        if size < 1.0 or (size == 1.0 and value - merit < 0.75 * decrement):
            break
        further = y + 2 * size * step
        value_further = problem.merit(further, t)
        if not value_further < merit:
            break
        size, merit, moved = 2 * size, value_further, further
    if problem.seen[0] is not moved:
        problem.merit(moved, t)  # (what harden reads)
    return moved


def _barrier(
    problem: _Problem, y: np.ndarray, stages: tuple[tuple[float, float, float], ...], stage_steps: int
) -> tuple[np.ndarray, int]:
    """The barrier method from ``y`` over ``stages``, at most ``stage_steps`` Newton steps in each
    stage, each stage stopping once its Newton decrement is within :data:`DECREMENT_J`; returns the
    last iterate and the Newton steps."""
    steps = 0
    for t, width, speed in stages:
        problem.model.width_nm, problem.model.speed = width, speed
        for _ in range(stage_steps):
            step, decrement = problem.newton(y, t)
            steps += 1
            if decrement / 2 <= DECREMENT_J * t:
                break
            moved = _line_search(problem, y, step, decrement, t)
            if moved is None:
                break
            y = moved
            problem.harden(y)
    return y, steps
