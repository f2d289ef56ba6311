"""The compiled kernels (wipmpc/jit.py): any array layout, NumPy's arithmetic semantics."""

from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np
import pytest

from wipmpc.ismpc.prediction import HorizonModel, rollout, zoh_closed_form, zoh_discretize
from wipmpc.ismpc.stability import stability_row
from wipmpc.jit import kernel


def _model(rng: np.random.Generator, N: int, n_u: int) -> HorizonModel:
    A = np.zeros((N, 2, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = rng.uniform(20.0, 40.0, N)  # the unstable pitch
    A[:, 1, 1] = rng.uniform(-1.0, 0.0, N)
    B = np.zeros((N, 2, n_u))
    B[:, 1] = rng.normal(size=(N, n_u))
    Phi, Gamma = zoh_closed_form(A, 0.02)
    return HorizonModel(
        A=A,
        B=B,
        f_bar=rng.normal(size=(N, 2)),
        Phi=Phi,
        Gamma=Gamma,
        Psi_inv=np.tile(np.eye(n_u), (N, 1, 1)),
        Psi_inv_alpha=np.zeros((N, n_u)),
    )


def _strided(a: np.ndarray) -> np.ndarray:
    """The same values as a view that is not contiguous (every other element of a larger array)."""
    big = np.zeros(a.shape[:-1] + (2 * a.shape[-1],))
    big[..., ::2] = a
    view = big[..., ::2]
    assert not view.flags["C_CONTIGUOUS"]
    return view


def test_a_kernel_gives_the_same_numbers_on_views_as_on_contiguous_arrays():
    rng = np.random.default_rng(3)
    N, n_u = 25, 6
    model = _model(rng, N, n_u)
    q0, nu0 = rng.normal(size=4 + n_u - 2), rng.normal(size=3 + n_u - 2)
    U = rng.normal(size=(N, n_u))
    contiguous = rollout(q0, nu0, U, model, 0.02)
    strided = rollout(_strided(q0[None])[0], _strided(nu0[None])[0], _strided(U), model, 0.02)
    np.testing.assert_allclose(strided.q, contiguous.q, rtol=1e-14, atol=0.0)
    np.testing.assert_allclose(strided.nu, contiguous.nu, rtol=1e-14, atol=0.0)
    tail = SimpleNamespace(w=np.array([5.5, 1.0]), eta_u_target=0.3)  # what eq. (13) reads of TerminalPitch
    model_views = HorizonModel(
        A=model.A,
        B=_strided(model.B),
        f_bar=_strided(model.f_bar),
        Phi=_strided(model.Phi),
        Gamma=_strided(model.Gamma),
        Psi_inv=model.Psi_inv,
        Psi_inv_alpha=model.Psi_inv_alpha,
    )
    row, rhs = stability_row(model, np.array([0.01, -0.2]), tail)
    row_v, rhs_v = stability_row(model_views, np.array([0.01, -0.2]), tail)
    np.testing.assert_allclose(row_v, row, rtol=1e-14, atol=0.0)
    assert abs(rhs_v - rhs) <= 1e-14 * abs(rhs)


def test_the_closed_form_zoh_equals_van_loan_on_views_and_falls_back_where_it_must():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(12, 2, 2))
    A[3] = [[0.0, 1.0], [0.0, 0.0]]  # a double integrator: repeated eigenvalue 0 (Van Loan's expm)
    A[5] = [[0.0, 1.0], [-30.0, -0.1]]  # complex eigenvalues
    Phi, Gamma = zoh_closed_form(_strided(A), 0.02)
    Phi_ref, Gamma_ref = zoh_discretize(A, 0.02)
    np.testing.assert_allclose(Phi, Phi_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Gamma, Gamma_ref, rtol=1e-12, atol=1e-14)


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="without the JIT, Python's arithmetic")
def test_kernels_divide_by_zero_as_numpy_does():
    @kernel("f8(f8, f8)")
    def ratio(a, b):
        return a / b

    assert ratio(1.0, 0.0) == np.inf
    assert ratio(-1.0, 0.0) == -np.inf
    assert np.isnan(ratio(0.0, 0.0))


def test_kernels_compile_without_a_cache_where_none_can_be_written(monkeypatch):
    """A read-only install with no writable HOME: Numba has no cache locator; the kernel compiles uncached."""
    import numba

    from wipmpc import jit

    real = numba.njit

    def njit(*args, cache=False, **kwargs):
        if cache:
            raise RuntimeError("cannot cache function 'f': no locator available for file '/ro/f.py'")
        return real(*args, cache=cache, **kwargs)

    monkeypatch.setattr(jit.numba, "njit", njit)

    @jit.kernel("f8(f8[:])")
    def total(x):
        s = 0.0
        for v in x:
            s += v
        return s

    assert total(np.arange(4.0)) == 6.0
