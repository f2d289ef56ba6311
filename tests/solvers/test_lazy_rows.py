"""Constraint generation (lazy rows), the equality-constrained minimizer, slack screening, the dual route."""

from __future__ import annotations

import numpy as np
import pytest

from wipmpc.ismpc.qp import QP, SoftRows, solve_with_soft_rows, with_soft_rows
from wipmpc.solvers import make_workspace
from wipmpc.solvers.lazy import LazyRowsWorkspace, equality_constrained_minimizer
from wipmpc.solvers.registry import available_solvers


def _random_qp(rng: np.random.Generator, n: int, m: int, tight: float) -> QP:
    """A feasible QP (x0 satisfies every row with margin ∝ tight) whose unconstrained optimum is far."""
    M = rng.normal(size=(n, n))
    G = rng.normal(size=(m, n))
    A = rng.normal(size=(1, n))
    x0 = rng.normal(size=n)
    return QP(
        H=M @ M.T + n * np.eye(n),
        g=rng.normal(size=n) * 10 * n,
        G=G,
        h=G @ x0 + np.abs(rng.normal(size=m)) * tight,
        A=A,
        b=A @ x0,
    )


@pytest.mark.parametrize("solver", [s for s in ("quadprog", "daqp") if s in available_solvers()])
def test_lazy_rows_give_the_full_solution(solver):
    """Constraint generation returns the QP's solution and multipliers, active rows or none."""
    rng = np.random.default_rng(6)
    lazy = LazyRowsWorkspace(make_workspace(solver))
    plain = make_workspace(solver)
    for tight in (100.0, 1.0, 0.1):  # no active row, a few, many
        for _ in range(4):
            qp = _random_qp(rng, 30, 80, tight)
            ref, got = plain.solve(qp), lazy.solve(qp)
            assert ref.ok and got.ok
            np.testing.assert_allclose(got.x, ref.x, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(got.z, ref.z, rtol=1e-6, atol=1e-7)
            assert qp.max_violation(got.x) < 1e-9
    lazy.solve(qp)
    assert lazy.rounds == 1  # the same QP again: the remembered active rows are all it needs


def test_equality_constrained_minimizer_satisfies_kkt():
    rng = np.random.default_rng(7)
    qp = _random_qp(rng, 20, 0, 1.0)
    qp = QP(H=qp.H, g=qp.g, A=rng.normal(size=(3, 20)), b=rng.normal(size=3))
    r = equality_constrained_minimizer(qp)
    np.testing.assert_allclose(qp.H @ r.x + qp.g + qp.A.T @ r.y, 0.0, atol=1e-10)
    np.testing.assert_allclose(qp.A @ r.x, qp.b, atol=1e-12)


def test_equality_constrained_minimizer_with_either_factor():
    """Given the upper factor R or the lower one L = Rᵀ (the workspace's), one row or several: same answer."""
    from scipy.linalg import lapack

    rng = np.random.default_rng(12)
    base = _random_qp(rng, 20, 0, 1.0)
    R = lapack.dpotrf(base.H, lower=0, clean=1)[0]
    L = lapack.dpotrf(base.H.T, lower=1, clean=0)[0]  # as LazyRowsWorkspace factors H
    for rows in (1, 3):
        qp = QP(H=base.H, g=base.g, A=rng.normal(size=(rows, 20)), b=rng.normal(size=rows))
        ref = equality_constrained_minimizer(qp)
        for got in (equality_constrained_minimizer(qp, R), equality_constrained_minimizer(qp, L, lower=True)):
            np.testing.assert_allclose(got.x, ref.x, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(got.y, ref.y, rtol=1e-10, atol=1e-12)


def test_slack_screening_is_exact():
    """Slacks fixed at zero first: same solution as the soft QP, whether a limit binds or not."""
    rng = np.random.default_rng(8)
    ws = make_workspace("daqp")
    n = 12
    for rhs_scale, rho1 in ((5.0, 1e4), (-0.5, 1e4), (-0.5, 1e-2)):  # slack idle / binding hard / cheap slack
        base = _random_qp(rng, n, 6, 5.0)
        C = rng.normal(size=(8, n))
        P = np.zeros((8, 2))
        P[:4, 0] = P[4:, 1] = 1.0
        soft = SoftRows(C, P, rhs_scale + 0.1 * rng.normal(size=8), rho1, 10.0)
        full = with_soft_rows(base, C, P, soft.d, soft.rho1, soft.rho2)
        ref = ws.solve(full)
        hard = QP(base.H, base.g, np.vstack([base.G, C]), np.r_[base.h, soft.d], base.A, base.b)
        got, _ = solve_with_soft_rows(ws, hard, soft, base.G.shape[0])
        assert ref.ok and got.ok
        np.testing.assert_allclose(got.x, ref.x, rtol=1e-8, atol=1e-8)


def test_reduced_qp_through_its_dual():
    """The dual route (backend on the multipliers, the LAPACK factor of H reused) gives the primal answer."""
    from scipy.linalg import lapack

    from wipmpc.solvers.lazy import dual_of_reduced

    rng = np.random.default_rng(10)
    ws = make_workspace("daqp")
    for tight in (1.0, 0.01):
        qp = _random_qp(rng, 25, 6, tight)
        R = lapack.dpotrf(qp.H, lower=0, clean=1)[0]
        L = lapack.dpotrf(qp.H.T, lower=1, clean=0)[0]  # the lower factor LazyRowsWorkspace passes
        ref = ws.solve(qp)
        for got in (dual_of_reduced(qp, R, ws), dual_of_reduced(qp, L, ws, lower=True)):
            assert got.ok and ref.ok
            np.testing.assert_allclose(got.x, ref.x, rtol=1e-8, atol=1e-8)
            np.testing.assert_allclose(got.z, ref.z, rtol=1e-6, atol=1e-7)
    # dependent rows: the dual has no unique answer and is refused (the primal route takes over)
    qp = _random_qp(rng, 25, 3, 1.0)
    qp = QP(qp.H, qp.g, np.vstack([qp.G, qp.G[:1]]), np.r_[qp.h, qp.h[:1]], qp.A, qp.b)
    R = lapack.dpotrf(qp.H, lower=0, clean=1)[0]
    assert not dual_of_reduced(qp, R, ws).ok


def test_constraint_generation_hands_every_row_to_the_solver_at_its_round_limit():
    """A QP that needs several rounds: with a limit of one round the call stops generating rows and
    solves the whole QP once (the answer, not a failure: many active rows, e.g. torque limits
    along the horizon, are a reason to see them all, not to give up)."""
    rng = np.random.default_rng(11)
    qp = _random_qp(rng, 30, 80, 0.1)  # many active rows: more than one round
    lazy = LazyRowsWorkspace(make_workspace("daqp"))
    ref = lazy.solve(qp)
    assert ref.ok and lazy.rounds > 1
    lazy = LazyRowsWorkspace(make_workspace("daqp"))
    lazy.max_rounds = 1
    calls = lazy.backend_calls
    result = lazy.solve(qp)
    assert result.ok and lazy.rounds == 2 and lazy.backend_calls > calls
    np.testing.assert_allclose(result.x, ref.x, atol=1e-7)
    assert np.all(qp.G @ result.x <= qp.h + 1e-7)


def test_constraint_generation_starts_no_round_past_a_hard_deadline():
    import time

    rng = np.random.default_rng(11)
    qp = _random_qp(rng, 30, 80, 0.1)
    lazy = LazyRowsWorkspace(make_workspace("daqp"))
    lazy.deadline_cpu_s = time.thread_time() - 1.0  # already spent
    result = lazy.solve(qp)
    assert not result.ok and result.status == "over budget" and lazy.rounds == 1
