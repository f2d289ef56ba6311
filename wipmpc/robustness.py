"""Robustness figures: what the plant and the controller assumed, and the disturbance estimate.

Pure functions on robots and logs, called by ``metrics.summarize`` and ``simulation.simulate``.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def model_assumptions(
    robot: Any, perturbation: Any, estimator_on: bool, controller_robot: Any | None = None
) -> dict[str, Any]:
    """What the plant applied and what the controller's model held: joint friction and the estimator.

    Args:
        robot: The robot of the description (its ``friction`` is the URDF's).
        perturbation: The plant's :class:`~wipmpc.robot.perturbation.ModelPerturbation`: its
            ``friction_scale`` on the URDF's damping and friction and the extra wheel and arm values.
        estimator_on: Whether the controller estimated a disturbance.
        controller_robot: The controller's model when it is not ``robot`` (``[mpc] controller_model
            = "plant"``: the plant's own), or None.

    ``controller_model`` says which: "nominal" (the description's) or "plant".
    """
    from wipmpc.robot.perturb import plant_friction

    f = getattr(robot if controller_robot is None else controller_robot, "friction", None)
    urdf = None if f is None else f.summary()
    applied = plant_friction(robot, perturbation)
    plant = None if applied is None else applied.summary()
    modeled = bool(f is not None and f.modeled and not f.is_zero)
    return {
        "plant_joint_friction": plant["joints"] if plant else {},
        "controller_joint_friction": urdf["joints"] if modeled else {},
        "friction_smoothing_rad_s": None if applied is None else applied.smoothing_rad_s,
        "disturbance_estimator": bool(estimator_on),
        "controller_model": "nominal" if controller_robot is None else "plant",
    }


def estimate_summary(log: Any) -> dict[str, Any] | None:
    """The final disturbance estimate ŵ and when it settled, from ``log.extra["disturbance"]``.

    ``settled_s`` is the first time after which every entry stays within 10 % of its final value
    (or 0.05 in its unit, whichever is larger); None without the estimator. With the adaptation
    (:mod:`wipmpc.ismpc.adaptation`) ``inertial`` holds the final θ̂ by name, its units and when it
    settled (the same rule); with the friction estimate (``[estimator] friction``) ``friction`` holds
    each actuated joint's final damping and Coulomb friction and when they settled; with the latency
    identified (``[estimator] identify_delay``) ``delay_steps`` holds the final d̂ and when it last changed.
    """
    w = getattr(log, "extra", {}).get("disturbance")
    if w is None or len(w) == 0:
        return None
    w = np.asarray(w, dtype=float)
    t = np.asarray(log.t, dtype=float)[: w.shape[0]]
    out: dict[str, Any] = {
        "final": w[-1].tolist(),
        "units": "generalized force per ν entry: [N] on v, [N·m] on ω, v_φ, v_a",
        "settled_s": settling_time(t, w),
    }
    friction = log.extra.get("friction")
    if friction is not None and len(friction) > 0:  # (steps, 2, n_u): damping, Coulomb per actuated joint
        friction = np.asarray(friction, dtype=float)
        names = [str(n) for n in log.extra["friction_joints"]]
        out["friction"] = {
            "final": {n: {"damping": float(b), "friction": float(c)} for n, b, c in zip(names, *friction[-1])},
            "units": "damping [N·m·s/rad], friction (Coulomb) [N·m]: the model's plus the estimated corrections",
            "settled_s": settling_time(t[: friction.shape[0]], friction.reshape(friction.shape[0], -1), floor=0.01),
        }
    delay = log.extra.get("delay_steps")
    if delay is not None and len(delay) > 0:  # the identified latency d̂ per step
        delay = np.asarray(delay, dtype=float)
        changed = np.flatnonzero(np.diff(delay) != 0)
        out["delay_steps"] = {
            "final": int(delay[-1]),
            "units": "control steps ([estimator] identify_delay)",
            "settled_s": float(t[changed[-1] + 1]) if changed.size else float(t[0]),
        }
    theta = log.extra.get("inertial")
    if theta is not None and len(theta) > 0:
        theta = np.asarray(theta, dtype=float)
        names = [str(n) for n in log.extra["inertial_names"]]
        out["inertial"] = {
            "final": dict(zip(names, theta[-1].tolist(), strict=True)),
            "units": dict(zip(names, (str(u) for u in log.extra["inertial_units"]), strict=True)),
            "settled_s": settling_time(t[: theta.shape[0]], theta, floor=0.01),
        }
    return out


def settling_time(t: np.ndarray, w: np.ndarray, rel: float = 0.1, floor: float = 0.05) -> float | None:
    """First time after which every column of ``w`` stays within max(rel·|final|, floor) of its final value."""
    if w.shape[0] == 0:
        return None
    tol = np.maximum(rel * np.abs(w[-1]), floor)
    outside = np.any(np.abs(w - w[-1]) > tol, axis=1)
    idx = np.flatnonzero(outside)
    if idx.size == 0:
        return float(t[0])
    return float(t[min(idx[-1] + 1, t.size - 1)])


def true_disturbance(controller_robot: Any, plant_robot: Any, log: Any) -> np.ndarray:
    """The generalized force the controller's model misses at each logged step, shape (T, nv).

    With the plant integrating M_p ν̇ + c_p = E τ (its own robot, friction included), the model
    M ν̇ + c = E τ + w holds along the plant's motion iff w = M ν̇_p + c − E τ with
    ν̇_p = M_p⁻¹(E τ − c_p): evaluated at each logged state and applied torque. Pushes are not in it.
    """
    from wipmpc.dynamics.reduced_model import actuation_matrix, dynamics_terms
    from wipmpc.robot.joint_dynamics import friction_in_reduced

    def model_friction(robot: Any, nu: np.ndarray, plant: bool) -> np.ndarray:
        f = robot.friction
        if f is None or (not plant and not f.modeled):
            return np.zeros(robot.nv)
        return friction_in_reduced(f, robot.G_pin, nu)

    E = actuation_matrix(controller_robot)
    dc, dp = controller_robot.model.createData(), plant_robot.model.createData()
    out = np.empty((log.t.size, controller_robot.nv))
    for k in range(log.t.size):
        q, nu, tau = log.q[k], log.nu[k], log.tau[k]
        Mp, cp = dynamics_terms(plant_robot, dp, q, nu)
        nu_dot = np.linalg.solve(Mp, E @ tau - cp - model_friction(plant_robot, nu, True))
        Mc, cc = dynamics_terms(controller_robot, dc, q, nu)
        out[k] = Mc @ nu_dot + cc + model_friction(controller_robot, nu, False) - E @ tau
    return out
