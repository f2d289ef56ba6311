"""The time series a closed-loop run records, sampled at each control instant t_k.

Row k holds the measured state at t_k and the torque held over [t_k, t_k + δ].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class SimulationLog:
    """Arrays of one run; T rows, one per control step.

    Attributes:
        t: Times t_k [s], shape (T,).
        q: Reduced configurations (x, y, θ, φ, q_a), shape (T, 4 + n_a).
        nu: Reduced velocities (v, ω, v_φ, v_a), shape (T, 3 + n_a).
        tau: Applied torques (wheels right/left, then q_a order) [N·m], shape (T, 2 + n_a).
        tau_commanded: Torques of eq. (17) before saturation [N·m], shape (T, 2 + n_a).
        tau_limit: Symmetric torque limits τ_M [N·m], shape (2 + n_a,).
        actuator_names: Names of the 2 + n_a actuators, in τ order.
        r: Task values h(q) [m], shape (T, m).
        r_d: Desired task values r_d(t_k) [m], shape (T, m).
        task_kind: "navigation" or "hand_position" (or a user task's kind).
        phi_star: Static-equilibrium pitch φ* of the terminal posture [rad], shape (T,).
        eta_u: Unstable pitch component η_u at t_k [rad/s], shape (T,).
        eta_u_target: Its terminal target −f_u*/λ_u* of eq. (13), shape (T,).
        skeleton: World positions of named robot points [m], shape (T, P, 3).
        skeleton_names: The P point names.
        skeleton_edges: Pairs of point indices drawn as links.
        wheel_radius: R [m], for drawing the wheels around the wheel centre points.
        wheel_point_indices: Indices into the points of the right and left wheel centres.
        mpc_ms: Wall time of each controller step [ms], shape (T,).
        qp_ok: Whether the QP of step k was solved, shape (T,).
    """

    t: np.ndarray
    q: np.ndarray
    nu: np.ndarray
    tau: np.ndarray
    tau_commanded: np.ndarray
    tau_limit: np.ndarray
    actuator_names: list[str]
    r: np.ndarray
    r_d: np.ndarray
    task_kind: str
    phi_star: np.ndarray
    eta_u: np.ndarray
    eta_u_target: np.ndarray
    skeleton: np.ndarray
    skeleton_names: list[str]
    skeleton_edges: list[tuple[int, int]]
    wheel_radius: float
    wheel_point_indices: tuple[int, ...]
    mpc_ms: np.ndarray
    qp_ok: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def tracking_error(self) -> np.ndarray:
        """Norm of r_d − r at each sample [m]."""
        return np.linalg.norm(self.r_d - self.r, axis=1)

    def save_npz(self, path: Path) -> None:
        """Writes every field to one compressed npz file (strings as arrays)."""
        extra: dict[str, Any] = {f"extra_{k}": v for k, v in self.extra.items()}
        np.savez_compressed(
            path,
            t=self.t,
            q=self.q,
            nu=self.nu,
            tau=self.tau,
            tau_commanded=self.tau_commanded,
            tau_limit=self.tau_limit,
            actuator_names=np.array(self.actuator_names),
            r=self.r,
            r_d=self.r_d,
            task_kind=np.array(self.task_kind),
            phi_star=self.phi_star,
            eta_u=self.eta_u,
            eta_u_target=self.eta_u_target,
            skeleton=self.skeleton,
            skeleton_names=np.array(self.skeleton_names),
            skeleton_edges=np.array(self.skeleton_edges, dtype=int).reshape(-1, 2),
            wheel_radius=np.array(self.wheel_radius),
            wheel_point_indices=np.array(self.wheel_point_indices, dtype=int),
            mpc_ms=self.mpc_ms,
            qp_ok=self.qp_ok,
            **extra,
        )

    @classmethod
    def load_npz(cls, path: Path) -> SimulationLog:
        """Reads a file written by :meth:`save_npz`."""
        with np.load(path, allow_pickle=False) as z:
            return cls(
                t=z["t"],
                q=z["q"],
                nu=z["nu"],
                tau=z["tau"],
                tau_commanded=z["tau_commanded"],
                tau_limit=z["tau_limit"],
                actuator_names=[str(s) for s in z["actuator_names"]],
                r=z["r"],
                r_d=z["r_d"],
                task_kind=str(z["task_kind"]),
                phi_star=z["phi_star"],
                eta_u=z["eta_u"],
                eta_u_target=z["eta_u_target"],
                skeleton=z["skeleton"],
                skeleton_names=[str(s) for s in z["skeleton_names"]],
                skeleton_edges=[(int(a), int(b)) for a, b in z["skeleton_edges"]],
                wheel_radius=float(z["wheel_radius"]),
                wheel_point_indices=tuple(int(i) for i in z["wheel_point_indices"]),
                mpc_ms=z["mpc_ms"],
                qp_ok=z["qp_ok"],
                extra={k[6:]: z[k] for k in z.files if k.startswith("extra_")},
            )
