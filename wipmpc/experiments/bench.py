"""Closed-loop timing of the controller step, per solver, formulation and horizon.

Every case runs the scenario's closed loop (the reduced-model plant) for a number of steps and
records :attr:`Plan.timing_ms` of every step but the first (one-off set-up work), split into
estimation / linearization / QP build / solve / total (the whole ``plan()`` call). The baseline
of each (scenario, horizon) is measured in the same run: the paper's formulation and solver
family — the condensed QP with the torque limits as general inequality rows and the slacks of the
soft limits, handed whole to quadprog through qpsolvers once per step (no workspace, no
constraint generation, no warm start). It is a backend choice of the same controller, not a
second controller. BLAS is pinned to one thread and garbage collection is kept out of the timed
steps (both by :func:`~wipmpc.simulation.simulate`).

Accuracy is checked, not assumed: every ``check_every`` steps, outside the timed step, an exact
controller (the condensed QP with quadprog, an active-set solver, every row) plans from the same state
along the same auxiliary trajectory, and the largest difference of the first torque is reported.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.config import DEFAULT_SOLVER
from wipmpc.ismpc.controller import ISMPC, Plan
from wipmpc.problem import Problem, build_problem
from wipmpc.scenarios.schema import load_scenario
from wipmpc.solvers.backend import QPBackend
from wipmpc.summary import jsonable

BASELINE_SOLVER = "quadprog"
PHASES = ("estimation", "linearization", "build", "solve", "total")
DEFAULT_SPARSE_SOLVER = "piqp"


@dataclass(frozen=True)
class BenchCase:
    """One row of the benchmark.

    Attributes:
        scenario: Scenario name or file.
        solver: QP backend.
        formulation: "condensed" or "sparse".
        horizon: N.
        baseline: The whole condensed QP to quadprog through qpsolvers (the ratio's denominator).
        lazy_rows: Constraint generation on the fast condensed path.
        prepared: The loop calls ``controller.prepare()`` between steps (the real-time iteration's
            preparation, :mod:`wipmpc.ismpc.preparation`): the step's total is then its feedback.
    """

    scenario: str
    solver: str
    formulation: str
    horizon: int
    baseline: bool = False
    lazy_rows: bool = True
    prepared: bool = False


class _Recorder:
    """A controller wrapper that keeps each plan's timing and checks its first torque now and then."""

    def __init__(self, controller: ISMPC, exact: ISMPC | None, check_every: int) -> None:
        self.controller = controller
        self.exact = exact
        self.check_every = check_every
        self.timing: list[dict[str, float]] = []
        self.tau_errors: list[float] = []
        self.backend_calls_start = _backend_calls(controller)

    @property
    def qp_failures(self) -> int:
        return self.controller.qp_failures

    @property
    def estimator(self) -> object:
        return self.controller.estimator

    def prepare(self, t_next: float | None = None) -> None:
        self.controller.prepare(t_next)

    def plan(self, t: float, state: RobotState) -> Plan:
        previous = self.controller.previous
        plan = self.controller.plan(t, state)
        self.timing.append(plan.timing_ms)
        k = len(self.timing) - 1
        if self.exact is not None and k % self.check_every == 0 and plan.qp_ok:
            self.exact.restore(previous)
            self.exact.pitch.set_disturbance(self.controller.pitch.w)
            if self.controller.latency is not None:  # the exact path plans from the same prediction x̂
                state = RobotState(q=plan.prediction.q[0], nu=plan.prediction.nu[0])
            reference = self.exact.plan(t, state)
            if reference.qp_ok:
                self.tau_errors.append(float(np.max(np.abs(reference.tau_commanded - plan.tau_commanded))))
        return plan


def _backend_calls(controller: ISMPC) -> int | None:
    ws = getattr(controller, "_workspace", None)
    return getattr(ws, "backend_calls", None)


def _stats(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {
        "median": float(np.median(values)),
        "p99": float(np.percentile(values, 99)),
        "max": float(np.max(values)),
    }


def make_problem(case: BenchCase) -> Problem:
    """The scenario with the case's solver, formulation and horizon."""
    scenario = load_scenario(case.scenario).with_overrides(
        mpc={"solver": case.solver, "formulation": case.formulation, "horizon": case.horizon},
        simulation={"prepare": case.prepared},
    )
    return build_problem(scenario)


def run_case(case: BenchCase, steps: int | None = None, check_every: int = 10) -> dict[str, Any]:
    """Runs one case's closed loop and returns its row (see :func:`run_bench`)."""
    from wipmpc.metrics import summarize
    from wipmpc.simulation import make_plant, simulate

    problem = make_problem(case)
    config = dataclasses.replace(problem.config, lazy_rows=case.lazy_rows and not case.baseline)
    controller = ISMPC(
        problem.model_robot, problem.model_task, problem.reference, config, workspace=_baseline_workspace(case)
    )
    exact = None
    if not case.baseline:
        exact_config = dataclasses.replace(
            problem.config,
            formulation="condensed",
            solver=BASELINE_SOLVER,
            lazy_rows=False,
            estimator=None,
            latency_steps=0,
        )  # it takes the controller's disturbance estimate (and latency prediction) at each check
        exact = ISMPC(problem.model_robot, problem.model_task, problem.reference, exact_config)
    recorder = _Recorder(controller, exact, check_every)
    duration = None if steps is None else steps * config.dt
    result = simulate(problem, controller=recorder, plant=make_plant(problem), duration_s=duration)  # type: ignore[arg-type]
    summary = summarize(result, problem).to_dict()
    timing = recorder.timing[1:]  # the first step includes one-off set-up work
    row: dict[str, Any] = {
        "scenario": problem.scenario.name,
        "solver": case.solver,
        "formulation": case.formulation,
        "horizon": case.horizon,
        "baseline": case.baseline,
        "backend": "whole QP via qpsolvers" if case.baseline else "workspace",
        "lazy_rows": bool(case.lazy_rows and not case.baseline and case.formulation == "condensed"),
        "prepared": case.prepared,
        "steps_timed": len(timing),
    }
    for phase in PHASES:
        row[f"{phase}_ms"] = _stats(np.array([t[phase] for t in timing]))
    preparation = np.array([t.get("preparation", 0.0) for t in timing])  # 0: the step did all of it
    row["preparation_ms"] = _stats(preparation)
    row["cycle_ms"] = _stats(np.array([t["total"] for t in timing]) + preparation)
    row["steps_prepared"] = int(sum("preparation" in t for t in timing))
    row["total_cpu_ms"] = _stats(np.array([t.get("total_cpu", np.nan) for t in timing]))
    calls = _backend_calls(controller)
    if calls is not None:
        solves = getattr(controller._workspace, "solves", 0) or 1
        row["backend_calls_per_solve"] = calls / solves
    row["tau_error_max_nm"] = max(recorder.tau_errors) if recorder.tau_errors else None
    row["tau_checks"] = len(recorder.tau_errors)
    row["status"] = summary["status"]
    row["message"] = summary["message"]
    row["rms_after_transient_m"] = summary["tracking_error_m"]["rms_after_transient"]
    row["torque_limit_violations"] = summary["torque_limit_violations"]
    row["qp_failures"] = summary["qp_failures"]
    return row


def _baseline_workspace(case: BenchCase) -> QPBackend | None:
    """The baseline's backend: the whole QP to ``case.solver`` through qpsolvers (None otherwise)."""
    if not case.baseline:
        return None
    from wipmpc.solvers.backend import Capabilities
    from wipmpc.solvers.registry import FunctionWorkspace, _qpsolvers_backend

    workspace = FunctionWorkspace(f"{case.solver} (qpsolvers)", _qpsolvers_backend(case.solver))
    workspace.capabilities = Capabilities(opaque=True)  # no warm start: quadprog takes none
    return workspace


def default_cases(
    scenarios: Iterable[str],
    solvers: Iterable[str] | None,
    formulations: Iterable[str],
    horizons: Iterable[int],
    all_rows: bool = False,
) -> list[BenchCase]:
    """Baseline first, then every solver × formulation that applies (each also with ``prepared``), per scenario and N.

    Without ``solvers``: the default solver on the condensed QP and PIQP on the sparse one.
    Dense-only solvers are skipped for the sparse formulation. ``all_rows`` adds, for the
    condensed formulation, the same solvers without constraint generation.
    """
    from wipmpc.solvers import sparse_solvers

    sparse_ok = set(sparse_solvers())
    cases = []
    for scenario in scenarios:
        for N in horizons:
            cases.append(BenchCase(scenario, BASELINE_SOLVER, "condensed", N, baseline=True))
            for formulation in formulations:
                names = (
                    list(solvers)
                    if solvers
                    else [DEFAULT_SOLVER if formulation == "condensed" else DEFAULT_SPARSE_SOLVER]
                )
                for name in names:
                    if formulation == "sparse" and name not in sparse_ok:
                        continue
                    cases.append(BenchCase(scenario, name, formulation, N))
                    cases.append(BenchCase(scenario, name, formulation, N, prepared=True))
                    if all_rows and formulation == "condensed":
                        cases.append(BenchCase(scenario, name, formulation, N, lazy_rows=False))
    return cases


def run_bench(
    cases: list[BenchCase],
    steps: int | None = None,
    check_every: int = 10,
    progress: Callable[[BenchCase], None] | None = None,
) -> list[dict[str, Any]]:
    """Runs every case and adds ``ratio_to_baseline`` (baseline median total / this median total).

    Returns:
        Rows with scenario, solver, formulation, horizon, baseline, path, lazy_rows, total_ms,
        estimation_ms, linearization_ms, build_ms, solve_ms (each {median, p99, max}), ratio_to_baseline,
        backend_calls_per_solve (fast condensed path), tau_error_max_nm (against an exact
        solve of the same step), closed-loop status, RMS tracking error, torque-limit violations.
    """
    rows = []
    for case in cases:
        if progress is not None:
            progress(case)
        rows.append(run_case(case, steps, check_every))
    base = {(r["scenario"], r["horizon"]): r["total_ms"]["median"] for r in rows if r["baseline"]}
    for r in rows:
        b = base.get((r["scenario"], r["horizon"]))
        r["ratio_to_baseline"] = None if b is None else b / r["total_ms"]["median"]
    return rows


def machine() -> dict[str, Any]:
    """What the numbers ran on."""
    import numpy
    import pinocchio

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pinocchio": pinocchio.__version__,
        "platform": platform.platform(),
        "load_average": load,
    }


def _label(r: dict[str, Any]) -> str:
    if r["baseline"]:
        return f"{r['solver']} via qpsolvers, whole QP (baseline)"
    if r["formulation"] == "condensed" and not r["lazy_rows"]:
        return f"{r['solver']} (all rows)"
    return r["solver"] + (" + prepare()" if r.get("prepared") else "")


def format_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table: one line per row, times in ms."""
    head = (
        f"{'scenario':16s} {'N':>4s} {'formulation':11s} {'solver':26s} "
        f"{'est':>6s} {'lin':>6s} {'build':>6s} {'solve':>6s} {'total':>6s} {'p99':>6s} {'max':>6s} "
        f"{'cpu99':>6s} {'prep':>6s} {'cycle':>6s} {'x base':>6s} "
        f"{'tau err':>8s} {'calls':>5s} {'status':6s}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        prep = r["preparation_ms"]["median"] if r.get("prepared") else float("nan")
        err = r.get("tau_error_max_nm")
        ratio = r.get("ratio_to_baseline")
        calls = r.get("backend_calls_per_solve")
        lines.append(
            f"{r['scenario']:16s} {r['horizon']:4d} {r['formulation']:11s} {_label(r):26s} "
            f"{r['estimation_ms']['median']:6.2f} {r['linearization_ms']['median']:6.2f} "
            f"{r['build_ms']['median']:6.2f} {r['solve_ms']['median']:6.2f} "
            f"{r['total_ms']['median']:6.2f} {r['total_ms']['p99']:6.2f} {r['total_ms']['max']:6.2f} "
            f"{r['total_cpu_ms']['p99']:6.2f} "
            f"{prep:6.2f} {r['cycle_ms']['median']:6.2f} "
            f"{'' if ratio is None else f'{ratio:6.1f}':>6s} {'' if err is None else f'{err:8.1e}':>8s} "
            f"{'' if calls is None else f'{calls:5.2f}':>5s} {r['status']:6s}"
        )
    lines.append(
        "est/lin/build/solve: medians over the timed steps [ms] (wall) of the estimator's update, eqs. (8)-(11), "
        "the QP, its solve;\n"
        "total: of the whole step (with the latency prediction and eq. (17)); p99, max: of the total (wall); "
        "cpu99: p99 of the step's thread CPU time (no preemption);\n"
        "prep: median of the prepare() calls between steps (+ prepare(): the loop makes them, as a real-time loop "
        "does while it waits for the next state; total is then the step's feedback, state to torque);\n"
        "cycle: median of total + prep (the controller's work per control interval);\n"
        "x base: baseline median / median (wall); tau err: largest |τ − τ_exact| [N·m] over the checked steps;\n"
        "calls: backend calls per QP with constraint generation (0: every QP was settled by the KKT solve)"
    )
    return "\n".join(lines)


def _equilibrated_cond(K: np.ndarray, passes: int = 20) -> float:
    """cond(S K S) after symmetric Ruiz scaling (every row's largest entry brought to 1).

    Raw condition numbers mix units (torques, angles, speeds); the scaled one is what a solver
    that equilibrates (as PIQP and OSQP do) works with.
    """
    K = np.array(K, dtype=float)
    for _ in range(passes):
        d = 1.0 / np.sqrt(np.maximum(np.max(np.abs(K), axis=1), 1e-300))
        K = d[:, None] * K * d[None, :]
    return float(np.linalg.cond(K))


def conditioning(scenario: str, horizons: Iterable[int], at_step: int = 100) -> list[dict[str, Any]]:
    """Condition numbers of the QP at one closed-loop step, per horizon, in both formulations.

    The closed loop runs with the default fast condensed controller up to ``at_step``; there the
    condensed QP (over U and over w) and the sparse one are built along the same auxiliary
    trajectory. Reported: cond(H) over U and over w, cond of the condensed KKT matrix
    [[H, aᵀ], [a, 0]] with the stability row a, the spread max‖a_i‖/min‖a_i‖ of a's stage blocks
    (the products of the unstable pitch model), and cond of the sparse KKT matrix [[P, Aᵀ], [A, 0]]
    (P alone is singular: the pitch states carry no cost).
    """
    from wipmpc.plants.reduced import ReducedModelPlant

    out = []
    for N in horizons:
        problem = make_problem(BenchCase(scenario, DEFAULT_SOLVER, "condensed", N))
        cfg = problem.config.with_paper_rows()  # the QP both formulations build
        dense = ISMPC(problem.model_robot, problem.model_task, problem.reference, cfg)
        sparse = ISMPC(
            problem.model_robot,
            problem.model_task,
            problem.reference,
            dataclasses.replace(cfg, formulation="sparse", solver=DEFAULT_SPARSE_SOLVER),
        )
        plant = ReducedModelPlant(problem.robot, problem.scenario.simulation.substep)
        plant.reset(problem.initial_state)
        state = plant.state
        for k in range(at_step):
            plan = dense.plan(k * cfg.dt, state)
            state = plant.step(plan.tau, cfg.dt)
        t = at_step * cfg.dt
        previous = dense.previous
        plan = dense.plan(t, state)
        n_u = problem.robot.n_u
        n = N * n_u
        H, a = plan.qp.H[:n, :n], None if plan.qp.A is None else plan.qp.A[:, :n]  # over U (no slacks)
        D = scipy.linalg.block_diag(*np.linalg.inv(plan.model.Psi_inv))  # u_i = Ψ̄_i w_i
        H_w = D.T @ H @ D
        sparse.restore(previous)
        sq = sparse.plan(t, state).qp
        row: dict[str, Any] = {"scenario": problem.scenario.name, "horizon": N, "step": at_step}
        row["cond_H_condensed_U"] = float(np.linalg.cond(H))
        row["cond_H_condensed_w"] = float(np.linalg.cond(H_w))
        if a is not None:
            kkt = np.block([[H, a.T], [a, np.zeros((1, 1))]])
            row["cond_KKT_condensed"] = float(np.linalg.cond(kkt))
            row["cond_KKT_condensed_scaled"] = _equilibrated_cond(kkt)
            norms = np.linalg.norm(a.reshape(N, n_u), axis=1)
            row["stability_row_spread"] = float(norms.max() / norms[norms > 0].min())
        H_sparse: Any = sq.H  # scipy.sparse
        A_sparse: Any = sq.A
        P, A = H_sparse.toarray(), A_sparse.toarray()
        kkt = np.block([[P, A.T], [A, np.zeros((A.shape[0], A.shape[0]))]])
        row["cond_KKT_sparse"] = float(np.linalg.cond(kkt))
        row["cond_KKT_sparse_scaled"] = _equilibrated_cond(kkt)
        row["n_condensed"], row["n_sparse"] = int(H.shape[0]), int(P.shape[0])
        out.append(row)
    return out


def format_conditioning(rows: list[dict[str, Any]]) -> str:
    """The conditioning table."""
    head = (
        f"{'scenario':16s} {'N':>4s} {'H(U)':>9s} {'H(w)':>9s} {'a spread':>9s} "
        f"{'KKT cond':>9s} {'scaled':>9s} {'KKT sparse':>10s} {'scaled':>9s}"
    )
    nan = float("nan")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['scenario']:16s} {r['horizon']:4d} {r['cond_H_condensed_U']:9.2e} {r['cond_H_condensed_w']:9.2e} "
            f"{r.get('stability_row_spread', nan):9.2e} {r.get('cond_KKT_condensed', nan):9.2e} "
            f"{r.get('cond_KKT_condensed_scaled', nan):9.2e} {r['cond_KKT_sparse']:10.2e} "
            f"{r['cond_KKT_sparse_scaled']:9.2e}"
        )
    lines.append(
        "condition numbers (2-norm) at one closed-loop step: H(U), H(w) the condensed Hessian over U and over "
        "w = Ψ̄⁻¹u;\na spread: max/min stage norm of the stability row (13); KKT: [[H, aᵀ], [a, 0]] condensed, "
        "[[P, Aᵀ], [A, 0]] sparse; scaled: after symmetric Ruiz equilibration"
    )
    return "\n".join(lines)


def save_json(
    rows: list[dict[str, Any]], path: Path, command: str, conditioning_rows: list[dict[str, Any]] | None = None
) -> None:
    """Writes the rows with the machine description and the command."""
    payload: dict[str, Any] = {"machine": machine(), "command": command, "rows": rows}
    if conditioning_rows:
        payload["conditioning"] = conditioning_rows
    Path(path).write_text(json.dumps(jsonable(payload), indent=2, allow_nan=False) + "\n")
