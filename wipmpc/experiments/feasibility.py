"""Static feasibility of a task under the torque limits: the least-loaded posture at each target.

A target r_d of a task that moves the arms is held at rest by a posture q = (x, y, θ, φ*(q_a), q_a)
with h(q) = r_d, φ* the pitch equilibrium (eq. 10) of the posture; at rest the actuated joints
carry the gravity torques g_a(q) of the arms (the wheels carry none at φ*). The least load

    ℓ(r_d) = min_q  max_j |g_j(q)| / τ_M,j   s.t.  h(q) = r_d,  q_a within its joint limits

says whether any posture holds r_d within the torque limits (ℓ ≤ 1). Evaluated on the *plant's*
model (its masses, centre of mass and payload: :func:`wipmpc.robot.perturb.perturb_robot`), it
tells a run that failed because no posture could hold the path from one the controller lost: a
slow reference is close to rest (hand-circle's centripetal acceleration is 7 % of g), so ℓ > 1
means the limit is exceeded at that point of the path whatever the controller does.

A joint at a position limit that its gravity torque presses it into rests on the stop, which
carries that torque: its motor needs nothing there (:func:`~wipmpc.dynamics.static_loads.motor_loads`;
an arm raised straight on its elbow's stop). The limits are taken as mechanical stops where the
plant has them (the MuJoCo plant, a real arm: ``stops = True``, the default); on the reduced plant,
which has none (its ``joint_stops`` is False), every load is the motor's.

ℓ is a minimum over postures at each target separately; it does not ask whether one posture can
follow another along the path (crossing the forearm's horizontal, where the elbow's gravity
torque peaks, may be needed and not be possible): ℓ ≤ 1 everywhere is necessary, not sufficient.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.dynamics.static_loads import arm_gravity, motor_loads, motor_torques
from wipmpc.robot.description import Robot
from wipmpc.tasks.task import Task


@dataclass(frozen=True)
class StaticLoad:
    """ℓ at one target and the posture that attains it.

    Attributes:
        target: r_d.
        load: ℓ, the largest |g_j| / τ_M,j of the least-loaded posture (inf: no posture reaches r_d).
        joint: The actuated joint that carries it.
        q: That posture (reduced coordinates), or None when r_d is out of reach.
        reach_error_m: ‖h(q) − r_d‖ of the posture found (≈ 0 when r_d is reachable).
        t_s: The time of the path the target is at [s] (:func:`path_load`), or None.
    """

    target: np.ndarray
    load: float
    joint: str
    q: np.ndarray | None
    reach_error_m: float
    t_s: float | None = None


class StaticLoadProblem:
    """ℓ(r_d) of :mod:`this module <wipmpc.experiments.feasibility>` on one robot model and task.

    Args:
        robot: The model the loads are computed on (the plant's, to judge a run).
        task: The task whose value h(q) must equal the target (built on ``robot`` or on a model
            with the same kinematics).
        starts: Arm postures to start the search from besides q_a = 0 (the problem is not
            convex: one start may end at the forearm's horizontal); None: a seeded spread.
        stops: Whether the joint limits are mechanical stops that carry a load pressing into them
            (the MuJoCo plant's, a real arm's); False: every load is the motor's (the reduced plant).
    """

    def __init__(self, robot: Robot, task: Task, starts: np.ndarray | None = None, stops: bool = True) -> None:
        self.robot, self.task = robot, task
        self.stops = stops
        self.pitch = PitchDynamics(robot)
        self.data = robot.model.createData()
        self.tau = np.asarray(robot.tau_limit, dtype=float)[2:]
        self.lower = np.asarray(robot.q_a_lower, dtype=float)
        self.upper = np.asarray(robot.q_a_upper, dtype=float)
        if starts is None:
            rng = np.random.default_rng(0)
            lo, hi = np.maximum(self.lower, -np.pi), np.minimum(self.upper, np.pi)
            starts = lo + (hi - lo) * rng.random((8, robot.n_a))
        self.starts = np.vstack([np.zeros(robot.n_a), np.atleast_2d(starts)])

    def _q(self, p: np.ndarray) -> np.ndarray:
        q = np.zeros(self.robot.nq)
        q[0], q[1], q[2] = p[0], p[1], p[2]
        q[4:] = p[3:]
        q[3] = self.pitch.equilibrium_pitch(q)  # eq. (10)
        return q

    def utilization(self, q: np.ndarray) -> np.ndarray:
        """|g_j(q)| / τ_M,j of the arm joints at rest (0 for a joint on a stop its weight presses it into)."""
        g = arm_gravity(self.robot, self.data, q)
        return motor_loads(g, q[4:], self.lower, self.upper, stops=self.stops) / self.tau

    def solve(self, target: np.ndarray, base: np.ndarray | None = None, start: np.ndarray | None = None) -> StaticLoad:
        """ℓ at ``target``.

        ``base`` = (x, y, θ) to start from (default: the target's x, y, θ = 0); ``start``: one more arm
        posture to start from (e.g. the last target's).
        """
        target = np.asarray(target, dtype=float)
        b0 = np.array([target[0], target[1] if target.size > 1 else 0.0, 0.0]) if base is None else base
        n = 3 + self.robot.n_a

        def signed(x: np.ndarray) -> np.ndarray:  # g_j / τ_M,j, 0 on a stop its weight presses it into
            q = self._q(x[:n])
            g = arm_gravity(self.robot, self.data, q)
            return motor_torques(g, q[4:], self.lower, self.upper, stops=self.stops) / self.tau

        constraints = [
            {"type": "eq", "fun": lambda x: self.task.value(self._q(x[:n])) - target},
            {"type": "ineq", "fun": lambda x: x[n] - signed(x)},
            {"type": "ineq", "fun": lambda x: x[n] + signed(x)},
        ]
        bounds = [(None, None)] * 3 + list(zip(self.lower, self.upper, strict=True)) + [(0.0, None)]
        best: StaticLoad | None = None
        starts = self.starts if start is None else np.vstack([start, self.starts])
        for qa in starts:
            p0 = np.r_[b0, np.clip(qa, self.lower, self.upper)]
            x0 = np.r_[p0, float(np.max(self.utilization(self._q(p0))))]
            res = minimize(
                lambda x: x[n],
                x0,
                method="SLSQP",
                bounds=bounds,
                constraints=constraints,
                options={"maxiter": 200, "ftol": 1e-9},
            )
            q = self._q(res.x[:n])
            err = float(np.linalg.norm(self.task.value(q) - target))
            util = self.utilization(q)
            load = float(np.max(util)) if err < 1e-3 else np.inf
            if best is None or load < best.load or (load == best.load == np.inf and err < best.reach_error_m):
                j = int(np.argmax(util))
                best = StaticLoad(target, load, self.robot.actuated_names[j], q if err < 1e-3 else None, err)
        assert best is not None
        return best


def reach_heights(robot: Robot, task: Task, samples: int = 300, seed: int = 0) -> tuple[float, float]:
    """The lowest and highest height a point task's value reaches at rest, over the arm joints' ranges [m].

    h(q)_z does not depend on the base's x, y, θ; at rest the pitch is φ*(q_a) (eq. 10). The
    extremes of ``samples`` seeded arm postures within the URDF limits (revolute joints within ±π)
    are refined by a bounded minimization from the best of them.
    """
    pitch = PitchDynamics(robot)
    lo = np.maximum(np.asarray(robot.q_a_lower, dtype=float), -np.pi)
    hi = np.minimum(np.asarray(robot.q_a_upper, dtype=float), np.pi)

    def height(q_a: np.ndarray) -> float:
        q = np.zeros(robot.nq)
        q[4:] = np.clip(q_a, lo, hi)
        q[3] = pitch.equilibrium_pitch(q)
        return float(task.value(q)[2])

    rng = np.random.default_rng(seed)
    postures = np.vstack([np.zeros(robot.n_a), lo, hi, lo + (hi - lo) * rng.random((samples, robot.n_a))])
    z = np.array([height(p) for p in postures])
    extremes = []
    for sign in (1.0, -1.0):  # lowest, then highest
        start = postures[int(np.argmin(sign * z))]
        res = minimize(lambda p, s=sign: s * height(p), start, method="L-BFGS-B", bounds=list(zip(lo, hi, strict=True)))
        extremes.append(min(float(sign * res.fun), float(np.min(sign * z))) * sign)
    return extremes[0], extremes[1]


def least_loads(
    robot: Robot,
    task: Task,
    targets: np.ndarray,
    follow_starts: int = 2,
    stop_out_of_reach: bool = False,
    stops: bool = True,
) -> list[StaticLoad]:
    """ℓ at each target (rows of ``targets``, e.g. samples of a path).

    The first from every start, each next one from the last posture found and the first
    ``follow_starts`` starts (q_a = 0 first). ``stop_out_of_reach``: stop after the first target
    no posture reaches (ℓ = inf; the search for one is the slowest). ``stops``: see
    :class:`StaticLoadProblem`.
    """
    problem = StaticLoadProblem(robot, task, stops=stops)
    every = problem.starts
    out: list[StaticLoad] = []
    last = None
    for r in np.atleast_2d(targets):
        problem.starts = every if last is None else every[:follow_starts]
        found = problem.solve(r, start=last)
        if found.q is not None:
            last = found.q[4:]
        out.append(found)
        if stop_out_of_reach and found.q is None:
            break
    problem.starts = every
    return out


def path_times(problem: Any, step_s: float = 0.15, max_points: int = 24) -> np.ndarray:
    """The times :func:`path_load` samples the run's reference at [s], in order (see there).

    Two thirds of ``max_points`` at most over one period, the rest evenly over the whole run unless
    the reference repeats itself with its period over the run (a circle; not a rising helix or a
    line); one time per distinct target (a set-point's is one).
    """
    duration = float(problem.scenario.simulation.duration)
    reference = problem.reference
    period = min(float(getattr(reference, "period", None) or duration), duration)
    times = np.arange(0.0, period, step_s)
    per_period = max(1, (2 * max_points) // 3)
    if times.size > per_period:
        times = np.linspace(0.0, period, per_period, endpoint=False)
    run = np.linspace(0.0, duration, max_points - times.size + 1)
    if period < duration:  # does the path repeat over the run? then one period shows it all
        shown = run[run + period <= duration]
        now, later = reference.evaluate(shown)[0], reference.evaluate(shown + period)[0]
        if now.size and np.allclose(now, later, atol=1e-6):
            run = np.zeros(0)
    times = np.unique(np.r_[times, run])
    _, first = np.unique(np.round(reference.evaluate(times)[0], 9), axis=0, return_index=True)
    return times[np.sort(first)]


def path_load(problem: Any, step_s: float = 0.15, max_points: int = 24, stops: bool = True) -> StaticLoad | None:
    """The worst ℓ along a run's path, on the run's plant model (its mismatch and payload).

    The reference is sampled every ``step_s`` over one period from t = 0 (its ``period``, at most the
    run's duration), at most two thirds of ``max_points`` times (evenly over the period when more
    would be needed), and with the rest evenly over the run's whole duration unless the path repeats
    itself (a helix that rises, a line that leaves the arm's reach after the first period), once per
    distinct target, in time order (:func:`path_times`); the search stops at a point out of reach
    (ℓ = inf, with its time ``t_s``). None for a task whose value is not a point in space (a ground
    task: the base carries no static load of the arms).

    Args:
        problem: The run's :class:`wipmpc.problem.Problem` (its scenario's disturbances give the plant).
        step_s: The reference's sampling [s].
        max_points: The most points sampled (each is a small optimization, ~0.1 s).
        stops: Whether the plant's joint limits are stops that carry a load (see
            :class:`StaticLoadProblem`; the run's plant says: ``joint_stops``).
    """
    from wipmpc.robot.perturb import perturb_robot

    if problem.task.dim != 3 or problem.robot.n_a == 0:
        return None
    times = path_times(problem, step_s, max_points)
    targets, _ = problem.reference.evaluate(times)
    plant = perturb_robot(problem.robot, problem.scenario.disturbances.perturbation)
    loads = least_loads(plant, problem.task, targets, stop_out_of_reach=True, stops=stops)
    k = max(range(len(loads)), key=lambda i: loads[i].load)
    return dataclasses.replace(loads[k], t_s=float(times[k]))


@dataclass(frozen=True)
class WayLoad:
    """ℓ_way: the least, over quasi-static ways from the start posture onto the path, of the largest load on the way.

    Attributes:
        load: The bottleneck max_j |g_j| / τ_M,j (inf: no posture of the grid reaches the path's heights).
        joint: The actuated joint that carries it at the bottleneck.
        q_a: The arm posture of the bottleneck.
        joints: The arm coordinates (names) the grid spans: the chain that moves the task's frame.
        points_per_joint: The grid's resolution.
    """

    load: float
    joint: str
    q_a: np.ndarray | None
    joints: tuple[str, ...]
    points_per_joint: int


def task_chain(robot: Robot, frame_id: int) -> list[int]:
    """The arm coordinates (indices into q_a) whose joints move the frame ``frame_id`` (its ancestors)."""
    model = robot.model
    frame = model.frames[frame_id]
    joint = int(frame.parentJoint if hasattr(frame, "parentJoint") else frame.parent)
    ancestors = set()
    while joint > 0:
        ancestors.add(joint)
        joint = int(model.parents[joint])
    joint_of = {model.joints[j].idx_v: j for j in range(1, model.njoints) if model.joints[j].nv == 1}
    return [i for i, v in enumerate(robot.idx_v_a) if joint_of.get(int(v)) in ancestors]


@dataclass(frozen=True)
class PostureGrid:
    """The rest loads of a grid of postures of the chain that moves the task's frame (:func:`posture_grid`).

    Attributes:
        load: max_j |g_j(q)| / τ_M,j at each node (shape (n,) * len(chain)).
        joint: Which arm joint (index into q_a) carries it.
        reaches: Whether the node's hand is at a height of the path (a neighbour on the other side of it).
        start: The node nearest the start posture.
        axes: Each chain joint's grid values [rad].
        chain: The chain's arm coordinates (indices into q_a).
        q_a0: The start's arm posture (the other joints stay there).
    """

    load: np.ndarray
    joint: np.ndarray
    reaches: np.ndarray
    start: tuple[int, ...]
    axes: list[np.ndarray]
    chain: list[int]
    q_a0: np.ndarray


def posture_grid(problem: Any, max_nodes: int = 4000, step_s: float = 0.15, stops: bool = True) -> PostureGrid | None:
    """The grid of :func:`way_load` on the run's plant model, or None (no frame task, no chain).

    ``stops``: whether a joint on a limit its load presses it into rests on a stop (see
    :class:`StaticLoadProblem`).
    """
    import itertools

    from wipmpc.robot.perturb import perturb_robot

    task = problem.task
    if task.dim != 3 or problem.robot.n_a == 0 or not hasattr(task, "frame_id"):
        return None
    robot = perturb_robot(problem.robot, problem.scenario.disturbances.perturbation)
    chain = task_chain(robot, task.frame_id)
    if not chain:
        return None
    period = float(getattr(problem.reference, "period", None) or problem.scenario.simulation.duration)
    targets, _ = problem.reference.evaluate(np.arange(0.0, period, step_s))
    heights = np.asarray(targets, dtype=float)[:, 2]
    n = int(min(61, max(5, round(max_nodes ** (1.0 / len(chain))))))
    lower = np.maximum(np.asarray(robot.q_a_lower, dtype=float)[chain], -np.pi)
    upper = np.minimum(np.asarray(robot.q_a_upper, dtype=float)[chain], np.pi)
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(lower, upper, strict=True)]
    pitch, data = PitchDynamics(robot), robot.model.createData()
    tau = np.asarray(robot.tau_limit, dtype=float)[2:]
    q0 = np.asarray(problem.initial_state.q, dtype=float)
    shape = (n,) * len(chain)
    load, arg, z = np.empty(shape), np.empty(shape, dtype=int), np.empty(shape)
    for idx in itertools.product(range(n), repeat=len(chain)):
        q = q0.copy()
        q[:3] = 0.0
        q[[4 + c for c in chain]] = [axes[k][i] for k, i in enumerate(idx)]
        q[3] = pitch.equilibrium_pitch(q)  # eq. (10)
        util = motor_loads(arm_gravity(robot, data, q), q[4:], robot.q_a_lower, robot.q_a_upper, stops=stops) / tau
        load[idx], arg[idx], z[idx] = float(np.max(util)), int(np.argmax(util)), float(task.value(q)[2])
    # a node reaches the path when a height of the path lies between its hand's and a neighbour's
    lo_z, hi_z = z.copy(), z.copy()
    for axis in range(len(chain)):
        for shift in (1, -1):
            moved = np.roll(z, shift, axis=axis)
            edge: list[slice | int] = [slice(None)] * len(chain)
            edge[axis] = 0 if shift == 1 else -1
            moved[tuple(edge)] = z[tuple(edge)]  # no wrap-around
            lo_z, hi_z = np.minimum(lo_z, moved), np.maximum(hi_z, moved)
    reaches = np.zeros(shape, dtype=bool)
    for h in heights:
        reaches |= (lo_z <= h) & (h <= hi_z)
    start = tuple(int(np.argmin(np.abs(axes[k] - q0[4 + c]))) for k, c in enumerate(chain))
    return PostureGrid(load, arg, reaches, start, axes, chain, q0[4:].copy())


def way_load(problem: Any, max_nodes: int = 4000, step_s: float = 0.15, stops: bool = True) -> WayLoad | None:
    """ℓ_way of a run on its plant model: can the arm get onto the path at all without a swing?

    ℓ (:func:`path_load`) asks for each point of the path whether some posture holds it; it does not
    ask whether the arm can go from its start posture to such a posture. Every way there passes
    postures in between, and at rest each of them costs the joints their gravity torques: bending
    a forearm from hanging to above its horizontal passes the horizontal, where the elbow's gravity
    torque peaks, unless the way raises the arm straight with the elbow resting on its stop (a
    joint on a stop its weight presses it into loads its motor with nothing). ℓ_way is the
    bottleneck (minimax) over the ways on a grid of the postures of the chain that moves the
    task's frame (the other joints at their start, the pitch at its equilibrium φ* of eq. (10),
    the base free in x, y, θ, so a posture reaches a point of the path
    when its hand has the point's height; :func:`posture_grid`):

        ℓ_way = min over grid paths from q_a(0) to a posture at a height of the path
                of max over the path's postures of max_j |g_j(q)| / τ_M,j,

    computed with Dijkstra's algorithm on the bottleneck. ℓ_way > 1: no quasi-static way onto the
    path exists; only a swing (momentum the controller does not plan) can get there. On a grid:
    exact up to the load's change over one grid step.

    Args:
        problem: The run's :class:`wipmpc.problem.Problem` (its disturbances give the plant).
        max_nodes: The grid's size: points per joint = max_nodes^(1/joints), at most 61.
        step_s: The reference's sampling for the path's heights [s] (over one period).
        stops: Whether the plant's joint limits are stops that carry a load (the straight arm on its
            elbow's stop is a way only then; see :class:`StaticLoadProblem`).

    Returns:
        None for a task that is not a frame's position or a robot without arm joints on its chain.
    """
    import heapq

    grid = posture_grid(problem, max_nodes, step_s, stops)
    if grid is None:
        return None
    load, shape = grid.load, grid.load.shape
    names = tuple(problem.robot.actuated_names[c] for c in grid.chain)
    best = np.full(shape, np.inf)
    best[grid.start] = load[grid.start]
    bottleneck = {grid.start: grid.start}  # the node of the way's largest load, per node reached
    heap = [(float(load[grid.start]), grid.start)]
    while heap:
        value, node = heapq.heappop(heap)
        if value > best[node]:
            continue
        if grid.reaches[node]:
            where = bottleneck[node]
            q_a = grid.q_a0.copy()
            q_a[grid.chain] = [grid.axes[k][i] for k, i in enumerate(where)]
            return WayLoad(value, problem.robot.actuated_names[int(grid.joint[where])], q_a, names, shape[0])
        for axis in range(len(shape)):
            for step in (-1, 1):
                nxt = list(node)
                nxt[axis] += step
                if not 0 <= nxt[axis] < shape[axis]:
                    continue
                key = tuple(nxt)
                candidate = max(value, float(load[key]))
                if candidate < best[key]:
                    best[key] = candidate
                    bottleneck[key] = key if load[key] > value else bottleneck[node]
                    heapq.heappush(heap, (candidate, key))
    return WayLoad(np.inf, "", None, names, shape[0])
