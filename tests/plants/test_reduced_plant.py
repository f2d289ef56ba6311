"""The reduced-model plant's own evaluation of eq. (2)."""

from __future__ import annotations

import numpy as np
from conftest import random_state

from wipmpc.plants.reduced import ReducedModelPlant


def test_preallocated_plant_dynamics_equal_dynamics_terms(robot):
    """The plant's eq. (2) evaluation (fewer copies, Cholesky solve) is the same function."""
    rng = np.random.default_rng(9)
    plant = ReducedModelPlant(robot)
    for _ in range(20):
        q, nu = random_state(rng, robot)
        tau = rng.normal(size=robot.n_u)
        fast, ref = plant._deriv(q, nu, tau), plant._deriv_reference(q, nu, tau)
        np.testing.assert_allclose(fast[0], ref[0], rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(fast[1], ref[1], rtol=1e-12, atol=1e-12)
