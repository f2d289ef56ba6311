"""``wipmpc bench``: its rows (no timing is asserted; the figures live in docs/PERFORMANCE.md)."""

from __future__ import annotations


def test_bench_json_rows(tmp_path):
    """`wipmpc bench --json` writes one row per case: timing fields, status, accuracy (no timing asserted)."""
    import json

    from click.testing import CliRunner

    from wipmpc.cli import main

    out = tmp_path / "bench.json"
    res = CliRunner().invoke(
        main, ["bench", "navigation-sine", "--steps", "4", "--horizon", "10", "--check-every", "2", "--json", str(out)]
    )
    assert res.exit_code == 0, res.output
    rows = json.loads(out.read_text())["rows"]
    assert [r["baseline"] for r in rows].count(True) == 1
    assert {(r["solver"], r["formulation"]) for r in rows} >= {("quadprog", "condensed"), ("piqp", "sparse")}
    for r in rows:
        for key in ("scenario", "solver", "formulation", "horizon", "baseline", "ratio_to_baseline"):
            assert key in r
        for key in ("total_ms", "linearization_ms", "build_ms", "solve_ms"):
            assert set(r[key]) == {"median", "p99", "max"}
            assert r["status"] in ("ok", "off-track")  # balanced; 4 steps end before the transient
        if not r["baseline"]:
            assert r["tau_error_max_nm"] < 1e-6
        # the rows with prepare() between steps: every timed step used one, and the cycle adds it
        assert r["steps_prepared"] == (r["steps_timed"] if r["prepared"] else 0)
        if r["prepared"]:
            assert r["preparation_ms"]["median"] > 0.0
            assert r["cycle_ms"]["median"] >= r["total_ms"]["median"]
    prepared = {(r["solver"], r["formulation"]) for r in rows if r["prepared"]}
    assert prepared == {("daqp", "condensed"), ("piqp", "sparse")}


def test_conditioning_builds_both_formulations_of_the_same_qp():
    """The scenario defaults linearize the rows in the state (condensed only): the conditioning
    study compares the paper's QP in both formulations, and its numbers are finite."""
    import math

    from wipmpc.experiments.bench import conditioning

    (row,) = conditioning("navigation-sine", [10], at_step=3)
    assert row["horizon"] == 10 and row["n_sparse"] > row["n_condensed"] == 10 * 6
    assert all(math.isfinite(v) and v >= 1.0 for k, v in row.items() if k.startswith("cond_"))
