"""A torque-margin-aware preferred arm posture for L_a (``[mpc] posture_margin``).

On by default (μ = :data:`DEFAULT_SHARE`) for a task that moves the arms, with the torque rows (15)
linearized in the state (``torque_configuration``), which is what lets the QP see the postures it
finds (:func:`wipmpc.problem.posture_margin`); off for a ground task.

L_a pulls q_a toward a constant q_pref. Under a load the model does not know (heavier links), the
posture that q_pref and the task select can need more gravity torque than a joint has (ALTER-EGO's
elbow holding the forearm horizontal: 1.03 of its 1.1 N·m), while other postures that put the hand
at the same point unload it (the forearm near vertical, the base supplying the horizontal
position). The linearized QP cannot find them: its torque rows know the torque only near the
auxiliary trajectory, and the way there crosses postures that need more torque still.

This module solves two small static problems at points of the reference along the horizon, over
p = (x, y, θ, q_a) with the pitch at the equilibrium φ*(q_a), for the target r_d(τ_j):

    q⁰_j = argmin  W_t ‖h(q) − r_d(τ_j)‖² + ‖q_a − q_pref‖²_{W_p}                (the posture L_a asks for)
    q¹_j = argmin  the same + W_g Σ_i max(0, ŝ |g_i(q)| / τ_M,i − μ)²            (with torque margin)

g_i the gravity torque of arm joint i at rest, ŝ the load scale that the disturbance estimate ŵ
implies on the arm joints (ŵ = (1 − s) g: ŝ = 1 − gᵀŵ_a / gᵀg), μ the allowed share of the limit.
The points τ_j = j Δ lie on a fixed time grid, Δ = ``period_steps`` control steps (0.1 s), that
covers the stage times t_k + i δ_p of L_a; each new point (one per Δ as the horizon moves) starts
from the point before it (a Gauss-Newton step with finite differences of h and g), so the
postures along the horizon are one branch, and half a period later one older point, in turn, gets
one more step (ŝ and the warm starts move; the two in different control steps keep the worst
step's time down). Stage i of L_a then uses
q_pref + β (q¹_a − q⁰_a)(t_k + i δ_p), the shift interpolated linearly between the grid's points,
with β = clip((max_j max_i ŝ|g_i(q⁰_j)|/τ_M,i − ν)/0.05, 0, 1) over the grid's points, ν = 0.97 the
activation share: nothing changes while every posture L_a asks for is feasible with 3 % to spare;
beyond, L_a is pulled toward the postures with the margin μ (which may be far: the shift must lead
the arm across postures that need more torque, e.g. the horizontal forearm).

One posture per stage, not the end of the horizon's for every stage: a turn of hand-circle asks for
different postures at the bottom and at the front of the circle, and one posture chosen for the
point 0.9 s ahead does not say what the stages before it need. Reduced plant, RMS after 5 s
[mm], the end-of-horizon posture → per stage: hand-circle with links × 1.1 (masses and inertias)
26.5 → 23.4, × 1.2 62.2 → 49.2, × 1.3 60.4 → 53.5, masses × 1.13 and inertias × 0.90 with 0.19 kg
in the left hand 37.9 → 25.1; helix × 1.2 3.5 → 2.3; the nominal runs' torques bit-identical; the
200-run MuJoCo campaigns 154 / 103 / 149 / 152 → 155 / 102 / 151 / 153 successes and 6 → 2 falls
(docs/ROBUSTNESS.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics
from wipmpc.dynamics.static_loads import arm_gravity
from wipmpc.robot.description import Robot
from wipmpc.tasks.task import Task

#: μ of a task that moves the arms when ``[mpc] posture_margin`` is unset (docs/ROBUSTNESS.md).
DEFAULT_SHARE = 0.7


@dataclass(frozen=True)
class PostureMargin:
    """Settings (``[mpc] posture_margin``: μ; 0 turns the module off)."""

    share: float = 0.0  # μ, the share of τ_M the gravity torque may take
    task_weight: float = 1e4  # W_t
    torque_weight: float = 1e3  # W_g
    activation: float = 0.97  # share of τ_M at q⁰ from which the shift begins
    blend: float = 0.05  # excess over the activation share at q⁰ for the full shift
    release_s: float = 5.0  # β falls back by at most (time since it was set) / release_s (it rises at once)
    period_steps: int = 5  # control steps between the grid's points, Δ / δ (the target moves slowly)
    limit_weight: float = 1e4  # joint-limit hinge
    starts_per_update: int = 3  # grid points whose q¹ may be started in one update (bounds the step time)


class TorqueMarginPosture:
    """The preferred posture of L_a shifted toward torque margin (module docstring)."""

    def __init__(
        self,
        robot: Robot,
        task: Task,
        pitch: BatchPitchDynamics,
        q_pref: np.ndarray,
        W_p: np.ndarray,
        settings: PostureMargin,
        dt: float = 0.02,
    ) -> None:
        self.robot, self.task, self.pitch, self.s = robot, task, pitch, settings
        self.q_pref = np.asarray(q_pref, dtype=float)
        self.W_p = np.asarray(W_p, dtype=float)
        self.data = robot.model.createData()
        self.tau_a = np.asarray(robot.tau_limit, dtype=float)[2:]
        self.lower = np.asarray(robot.q_a_lower, dtype=float)
        self.upper = np.asarray(robot.q_a_upper, dtype=float)
        self._grid: dict[int, _GridPoint] = {}
        self._spacing = settings.period_steps * dt  # [s] between the grid's times
        self._turn = 0
        self._beta_step = 0
        self.scale = 1.0
        self.beta = 0.0
        self.dt = dt
        self._count = 0
        self._out: np.ndarray | None = None

    def reset(self) -> None:
        """Forgets the warm starts (the next update starts from the measured posture)."""
        self._grid.clear()
        self._turn = 0
        self._beta_step = 0
        self.beta = 0.0
        self._count = 0
        self._out = None

    def _q(self, p: np.ndarray) -> np.ndarray:
        """The configuration of p = (x, y, θ, q_a) at the pitch equilibrium φ*(q_a)."""
        return self._qs(p[None, :])[0]

    def _qs(self, ps: np.ndarray) -> np.ndarray:
        """:meth:`_q` of each row of ps."""
        qs = np.zeros((ps.shape[0], self.robot.nq))
        qs[:, :3] = ps[:, :3]
        qs[:, 4:] = ps[:, 3:]
        qs[:, 3] = [self.pitch.equilibrium_pitch_fast(q) for q in qs]
        return qs

    def _gravity(self, q: np.ndarray) -> np.ndarray:
        return arm_gravity(self.robot, self.data, q)

    def _residuals(self, ps: np.ndarray, target: np.ndarray, torque: bool) -> np.ndarray:
        s = self.s
        qs = self._qs(ps)
        h = self.task.values(qs)
        r = [np.sqrt(s.task_weight) * (h - target[None, :])]
        r.append(np.sqrt(self.W_p)[None, :] * (ps[:, 3:] - self.q_pref[None, :]))
        r.append(
            np.sqrt(s.limit_weight) * (np.maximum(0, ps[:, 3:] - self.upper) + np.minimum(0, ps[:, 3:] - self.lower))
        )
        if torque:
            util = np.array([self.scale * np.abs(self._gravity(q)) / self.tau_a for q in qs])
            r.append(np.sqrt(s.torque_weight) * np.maximum(0.0, util - s.share))
        return np.concatenate(r, axis=1)

    def _gauss_newton(self, p: np.ndarray, target: np.ndarray, torque: bool, iterations: int = 1) -> np.ndarray:
        """Gauss-Newton steps on the residuals (finite-difference Jacobian, steps ≤ 0.3, backtracking)."""
        eps = 1e-5
        n = p.size
        for _ in range(iterations):
            ps = np.vstack([p, p[None, :] + eps * np.eye(n)])
            R = self._residuals(ps, target, torque)
            r0 = R[0]
            Jr = (R[1:] - r0[None, :]).T / eps
            H = Jr.T @ Jr + 1e-6 * np.eye(n)
            step = -np.linalg.solve(H, Jr.T @ r0)
            step *= min(1.0, 0.3 / max(float(np.max(np.abs(step))), 1e-12))  # scaled: still a descent direction
            cost0 = float(r0 @ r0)
            for _ in range(4):  # backtracking: the hinge terms make plain Gauss-Newton steps overshoot
                r = self._residuals((p + step)[None], target, torque)[0]
                if float(r @ r) < cost0:
                    p = p + step
                    break
                step = 0.5 * step
        return p

    def _start(self, p0: np.ndarray, target: np.ndarray) -> np.ndarray:
        """q¹ from three starts: q⁰ and q⁰ with its most loaded arm joint turned by ±0.5 rad; the best.

        The problem is not convex: at q⁰ a joint's gravity torque may be at its maximum over the
        joint's angle (the forearm horizontal), where its gradient vanishes and one start stays.
        """
        util = self.scale * np.abs(self._gravity(self._q(p0))) / self.tau_a
        a = int(np.argmax(util))
        starts = [p0.copy()]
        for d in (-0.5, 0.5):
            p = p0.copy()
            p[3 + a] = np.clip(p[3 + a] + d, self.lower[a], self.upper[a])
            starts.append(p)
        best, best_cost = starts[0], np.inf
        for p in starts:
            p = self._gauss_newton(p, target, True, 3)
            cost = float(np.sum(self._residuals(p[None], target, True) ** 2))
            if cost < best_cost:
                best, best_cost = p, cost
        return best

    def utilization(self, p: np.ndarray) -> float:
        """max_j ŝ |g_j| / τ_M,j at the posture p."""
        return float(np.max(self.scale * np.abs(self._gravity(self._q(p))) / self.tau_a))

    def update(
        self,
        q: np.ndarray,
        w: np.ndarray | None,
        times: np.ndarray,
        reference: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    ) -> np.ndarray:
        """The preferred posture of L_a at each stage time, from the measured q, ŵ and the reference.

        Args:
            q: The measured configuration at t_k.
            w: ŵ, or None without an estimator (ŝ = 1).
            times: The stage times t_k + i δ_p of L_a's terms, i = 0..N−1.
            reference: r_d at an array of times (``Reference.evaluate``).

        Returns:
            q_pref + β (q¹_a − q⁰_a) interpolated to each stage time, shape (N, n_a); q_pref itself,
            shape (n_a,), while β = 0 (every stage the same).

        A non-finite q (a lost measurement the controller could not bridge) leaves the state as it
        is and returns the last postures (q_pref before the first).
        """
        times = np.asarray(times, dtype=float)
        if not np.all(np.isfinite(q)):
            return self.q_pref if self._out is None else self._out
        self._count += 1
        phase = (self._count - 1) % self.s.period_steps
        if self._out is None or phase == 0:
            self._set_scale(q, w)
            self._extend(q, times, reference)
        elif phase == self.s.period_steps // 2:  # in another step than the extension: a lower worst step
            self._set_scale(q, w)
            self._refine()
        if self.beta == 0.0 or not self._grid:  # (no grid: its reference was not finite)
            self._out = self.q_pref
            return self._out
        grid = sorted(self._grid.items())
        tj = np.array([j * self._spacing for j, _ in grid])
        shift = np.array([(pt.p1 - pt.p0)[3:] if pt.p1 is not None else np.zeros(self.q_pref.size) for _, pt in grid])
        out = np.empty((times.size, self.q_pref.size))
        for a in range(self.q_pref.size):
            out[:, a] = np.interp(times, tj, shift[:, a])
        self._out = self.q_pref[None, :] + self.beta * out
        return self._out

    def _set_scale(self, q: np.ndarray, w: np.ndarray | None) -> None:
        """ŝ from ŵ at the measured q, in the steps that solve the static problems (the only ones that read it).

        Kept as it is without an estimate, or with the arms' gravity torques ≈ 0.
        """
        if w is None:
            return
        g = self._gravity(q)
        gg = float(g @ g)
        if gg > 1e-6:
            self.scale = min(max(1.0 - float(g @ w[3:]) / gg, 0.5), 2.0)  # clipped (a float: no array call)

    def _extend(
        self, q: np.ndarray, times: np.ndarray, reference: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    ) -> None:
        """Brings the grid of postures to cover the stage times (the new points from the ones before), sets β."""
        d = self._spacing
        lo, hi = int(np.floor(times[0] / d + 1e-9)), int(np.ceil(times[-1] / d - 1e-9))
        for j in [j for j in self._grid if j < lo or j > hi]:
            del self._grid[j]
        new = [j for j in range(lo, hi + 1) if j not in self._grid]
        if new:
            targets = reference(np.array(new, dtype=float) * d)[0]
            if not np.all(np.isfinite(targets)):
                return
            for j, target in zip(new, targets):
                before = self._grid.get(j - 1)
                if before is None:  # the first point (or a jump in time): from the measured posture
                    p0 = self._gauss_newton(np.r_[q[:3], q[4:]], target, False, 5)
                else:  # its neighbour Δ before is close: one step
                    p0 = self._gauss_newton(before.p0, target, False)
                self._grid[j] = _GridPoint(target, p0, self.utilization(p0))
        self._set_beta()

    def _refine(self) -> None:
        """One more Gauss-Newton step on one point of the grid, in turn (ŝ and the warm starts move), and β."""
        if not self._grid:
            return
        points = sorted(self._grid)
        self._turn = (self._turn + 1) % len(points)
        pt = self._grid[points[self._turn]]
        pt.p0 = self._gauss_newton(pt.p0, pt.target, False)
        pt.u0 = self.utilization(pt.p0)
        if pt.p1 is not None:
            pt.p1 = self._gauss_newton(pt.p1, pt.target, True)
        self._set_beta()

    def _set_beta(self) -> None:
        """β from the grid's most loaded q⁰ (it rises at once, falls over ``release_s``); q¹ where it is needed."""
        if not self._grid:
            return
        u0 = max(pt.u0 for pt in self._grid.values())
        beta = min(max((u0 - self.s.activation) / self.s.blend, 0.0), 1.0)
        steps, self._beta_step = self._count - self._beta_step, self._count  # since β was last set
        self.beta = max(beta, self.beta - steps * self.dt / self.s.release_s)
        if self.beta == 0.0 and u0 < self.s.activation - self.s.blend:
            for pt in self._grid.values():
                pt.p1 = None  # far from the activation: q¹ is not needed (nor computed)
            return
        budget = self.s.starts_per_update
        previous = None
        for j in sorted(self._grid):  # in time order, each from the one before: one branch of postures
            pt = self._grid[j]
            if pt.p1 is None and budget > 0:
                budget -= 1
                if previous is not None and previous.p1 is not None:
                    pt.p1 = self._gauss_newton(previous.p1, pt.target, True, 2)
                else:
                    pt.p1 = self._start(pt.p0, pt.target)
            previous = pt

    @property
    def p0(self) -> np.ndarray | None:
        """q⁰ at the last point of the grid (the end of the horizon), or None before the first update."""
        return self._grid[max(self._grid)].p0 if self._grid else None

    @property
    def p1(self) -> np.ndarray | None:
        """q¹ at the last point of the grid, or None where it is not computed."""
        return self._grid[max(self._grid)].p1 if self._grid else None


@dataclass
class _GridPoint:
    """The two static postures at one time of the grid: its target, q⁰ and its load, q¹ (or None)."""

    target: np.ndarray
    p0: np.ndarray
    u0: float
    p1: np.ndarray | None = None
