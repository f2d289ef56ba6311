"""Extension registries (tasks, references, plants, QP backends) and the QP backend contract."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

import wipmpc.solvers
from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.ismpc.budget import StepBudget
from wipmpc.ismpc.controller import ISMPC
from wipmpc.plants import PLANTS, ReducedModelPlant
from wipmpc.plants.reduced import reduced_plant
from wipmpc.problem import build_problem
from wipmpc.registry import Registry
from wipmpc.scenarios.schema import SCENARIO_DIR, load_scenario, scenario_from_dict
from wipmpc.simulation import make_plant, simulate
from wipmpc.solvers import BACKENDS, Capabilities, QPBackend, make_workspace
from wipmpc.solvers.quadprog_direct import QuadprogWorkspace
from wipmpc.solvers.registry import register_workspace


def test_registry_lists_valid_names_and_refuses_a_second_entry():
    reg: Registry[int] = Registry("widget")
    reg.register("b")(2)
    reg.add("a", 1)
    assert reg.names() == ["b", "a"] and dict(reg) == {"b": 2, "a": 1} and "a" in reg
    with pytest.raises(UnknownNameError, match=r"here: unknown widget 'c'; valid: b, a"):
        reg.get("c", "here")
    with pytest.raises(KeyError):  # a Mapping: missing keys are KeyErrors
        reg["c"]
    with pytest.raises(ValueError, match="already registered"):
        reg.add("a", 3)
    reg.remove("a")
    assert reg.names() == ["b"]


def test_list_shows_every_registry(counting_plant):
    from click.testing import CliRunner

    from wipmpc.cli import main

    res = CliRunner().invoke(main, ["list"])
    assert res.exit_code == 0, res.output
    lines = {line.split(":")[0].strip(): line for line in res.output.splitlines() if ":" in line}
    assert "navigation" in lines["Tasks"] and "hand_position" in lines["Tasks"]
    assert all(name in lines["References"] for name in ("sine", "circle", "helix", "setpoint", "line"))
    assert "counting" in lines["Plants"] and "mujoco" in lines["Plants"]
    assert "daqp" in lines["Solvers"] and "quadprog" in lines["Solvers"]


def test_scenario_errors_list_the_registered_types():
    raw = tomllib.loads((SCENARIO_DIR / "navigation-sine.toml").read_text())
    for section, key, names in (("task", "type", "navigation"), ("reference", "type", "helix")):
        bad = {**raw, section: {**raw[section], key: "nope"}}
        with pytest.raises(ConfigError, match=rf"\[{section}\] {key}: 'nope' is not one of: .*{names}"):
            scenario_from_dict(bad, SCENARIO_DIR / "x.toml")
    bad = {**raw, "simulation": {**raw["simulation"], "plant": "nope"}}
    with pytest.raises(ConfigError, match=r"\[simulation\] plant: 'nope' is not one of: reduced, mujoco"):
        scenario_from_dict(bad, SCENARIO_DIR / "x.toml")


# ---------------------------------------------------------------------------------------------
# plants


class _CountingPlant(ReducedModelPlant):
    name = "counting"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.steps = 0

    def step(self, tau, duration_s):
        self.steps += 1
        return super().step(tau, duration_s)


@pytest.fixture
def counting_plant():
    @PLANTS.register("counting")
    def counting(problem):
        reduced = reduced_plant(problem)
        return _CountingPlant(reduced.robot, substep_s=reduced.substep_s)

    yield "counting"
    PLANTS.remove("counting")


def test_registered_plant_is_chosen_by_the_scenario_and_offered_by_the_cli(counting_plant):
    from wipmpc.cli.choices import plant_choice

    assert counting_plant in plant_choice().choices
    raw = tomllib.loads((SCENARIO_DIR / "navigation-sine.toml").read_text())
    raw["simulation"] = {**raw["simulation"], "plant": counting_plant, "duration": 0.4, "transient": 0.2}
    problem = build_problem(scenario_from_dict(raw, SCENARIO_DIR / "counting.toml"))
    plant = make_plant(problem)
    result = simulate(problem, plant=plant)
    assert result.status == "ok" and result.plant == "counting"
    assert plant.steps == 20  # 0.4 s at δ = 0.02 s: the loop drove the registered plant


# ---------------------------------------------------------------------------------------------
# QP backends: the controller acts on the declared capabilities


class _Recording(QPBackend):
    """quadprog behind declared capabilities, recording the QPs and warm starts it is handed."""

    name = "recording"

    def __init__(self, capabilities: Capabilities) -> None:
        self.capabilities = capabilities
        self.inner = QuadprogWorkspace()
        self.calls: list = []

    def solve(self, qp, warm_start=None):
        self.calls.append((qp, warm_start))
        return self.inner.solve(qp, warm_start)


@pytest.fixture(scope="module")
def nav():
    import dataclasses

    from conftest import paper_rows

    problem = build_problem(load_scenario("navigation-sine"))
    return dataclasses.replace(problem, config=paper_rows(problem.config))  # native bounds need the paper's rows


def _run(nav, capabilities: Capabilities, steps: int = 8):
    """τ over a few closed-loop steps with a recording backend of these capabilities (all rows handed over)."""
    made: list[_Recording] = []

    def factory() -> _Recording:
        made.append(_Recording(capabilities))
        return made[-1]

    register_workspace("recording", factory)
    try:
        # no CPU budget: a step that a loaded machine slows past it would skip its solve (and its call)
        config = dataclasses.replace(nav.config, solver="recording", lazy_rows=False, step_budget=StepBudget())
        ctrl = ISMPC(nav.robot, nav.task, nav.reference, config)
        plant = ReducedModelPlant(nav.robot)
        plant.reset(nav.initial_state)
        taus = []
        for k in range(steps):
            tau = ctrl.step(k * config.dt, plant.state)
            taus.append(tau)
            plant.step(tau, config.dt)
    finally:
        BACKENDS.remove("recording")
    return np.array(taus), made[0].calls


def test_warm_start_only_for_backends_that_declare_it(nav):
    _, with_guess = _run(nav, Capabilities(warm_start=True), steps=3)
    _, without = _run(nav, Capabilities(warm_start=False), steps=3)
    assert with_guess and all(w is not None and w.shape == (qp.H.shape[0],) for qp, w in with_guess)
    assert without and all(w is None for _, w in without)


def test_native_bounds_change_the_qp_not_the_torques(nav):
    """Native bounds: torque limits handed over as bounds (w-variables), same optimum as with rows."""
    tau_rows, rows = _run(nav, Capabilities())
    tau_bounds, bounds = _run(nav, Capabilities(native_bounds=True))
    assert all(qp.lb is None and qp.ub is None for qp, _ in rows)
    assert all(qp.lb is not None and np.all(np.isfinite(qp.lb[: nav.robot.n_u])) for qp, _ in bounds)
    assert bounds[0][0].G.shape[0] < rows[0][0].G.shape[0]
    np.testing.assert_allclose(tau_bounds, tau_rows, atol=1e-6)


def test_opaque_backend_gets_the_whole_qp_once_per_step(nav):
    tau_plain, _ = _run(nav, Capabilities())
    tau_opaque, calls = _run(nav, Capabilities(opaque=True))
    n_u_total = nav.config.horizon * nav.robot.n_u
    assert len(calls) == 8  # one QP per step, slacks included
    assert all(qp.H.shape[0] > n_u_total for qp, _ in calls)
    np.testing.assert_allclose(tau_opaque, tau_plain, atol=1e-6)


def test_a_backend_must_declare_capabilities():
    class NoCapabilities(QPBackend):
        name = "bare"

        def solve(self, qp, warm_start=None):
            raise AssertionError("never called")

    wipmpc.solvers.register("bare")(NoCapabilities)
    try:
        with pytest.raises(TypeError, match="Capabilities"):
            make_workspace("bare")
    finally:
        BACKENDS.remove("bare")


def test_shipped_backends_declare_capabilities():
    from wipmpc.solvers import available_solvers

    for name in available_solvers():
        assert isinstance(make_workspace(name).capabilities, Capabilities), name
    assert make_workspace("piqp").capabilities.sparse and make_workspace("daqp").capabilities.native_bounds
