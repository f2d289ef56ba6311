"""Shared fixtures: the ALTER-EGO model and seeded random states."""

from __future__ import annotations

import numpy as np
import pytest

from wipmpc.robot.description import Robot, load_robot


@pytest.fixture(scope="session")
def robot() -> Robot:
    """The shipped ALTER-EGO description."""
    return load_robot("alter_ego")


def random_state(rng: np.random.Generator, robot: Robot, scale: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """A random (q, ν) in a physically plausible range."""
    q = np.r_[
        rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-0.4, 0.4), rng.uniform(-1, 1.5, robot.n_a)
    ]
    nu = rng.normal(0.0, scale, robot.nv)
    return q, nu


@pytest.fixture(scope="session", autouse=True)
def _one_blas_thread():
    """Small dense algebra: one BLAS thread is faster and steadier on a shared 2-core machine."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def paper_rows(config):
    """``config`` with the paper's torque rows (15) and L_a (:meth:`ISMPCConfig.with_paper_rows`)."""
    return config.with_paper_rows()
