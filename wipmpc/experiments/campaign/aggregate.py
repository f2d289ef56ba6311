"""A campaign's table: success rate, tracking-error percentiles of the successful runs, failures."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from wipmpc.experiments.campaign.spec import Campaign
from wipmpc.experiments.files import markdown_cell, write_json_atomic, write_text_atomic


def _percentiles(values: list[float]) -> dict[str, float | None]:
    arr = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if arr.size == 0:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    return {
        "p50": float(np.percentile(arr, 50)),
        "p90": float(np.percentile(arr, 90)),
        "p99": float(np.percentile(arr, 99)),
        "max": float(arr.max()),
    }


def aggregate(campaign: Campaign, records: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Success rate, tracking-error percentiles of the successful runs, worst case, failures."""
    rs = list(records.values())
    ok = [r for r in rs if r["success"]]
    worst = max(ok, key=lambda r: r.get("tracking_max_m") or 0.0, default=None)
    failures = [
        {
            k: r.get(k)
            for k in (
                "index",
                "run_seed",
                "scenario",
                "status",
                "message",
                "wheel_at_limit",
                "arm_at_limit",
                "static_load",
                "way_load",
                "sampled",
            )
        }
        | {"command": r.get("command")}
        for r in rs
        if not r["success"]
    ]
    return {
        "campaign": campaign.name,
        "source": str(campaign.source),
        "plant": campaign.plant,
        "scenarios": list(campaign.scenarios),
        "base_seed": campaign.seed,
        "runs": campaign.runs,
        "done": len(rs),
        "successes": len(ok),
        "success_rate": len(ok) / len(rs) if rs else None,
        "tracking_rms_m": _percentiles([r.get("tracking_rms_m") for r in ok]),
        "tracking_max_m": _percentiles([r.get("tracking_max_m") for r in ok]),
        "worst": None
        if worst is None
        else {k: worst.get(k) for k in ("index", "run_seed", "tracking_max_m", "tracking_rms_m", "sampled", "command")},
        "falls": sum(r.get("status") == "fell" for r in rs),
        "by_scenario": {
            name: {
                "done": sum(r["scenario"] == name for r in rs),
                "successes": sum(r["scenario"] == name for r in ok),
                "falls": sum(r["scenario"] == name and r.get("status") == "fell" for r in rs),
            }
            for name in campaign.scenarios
        },
        "failures": failures,
        "failure_seeds": [f["run_seed"] for f in failures],
        "distributions": describe(campaign),
        "latency_known": campaign.latency_known,
        "controller_model": campaign.controller_model,
    }


def describe(c: Campaign) -> dict[str, str]:
    """The campaign's distributions in words."""
    push = c.push
    return {
        "mass_scale": c.mass_scale.describe(),
        "inertia_scale": c.inertia_scale.describe(),
        "com_offset_m": ", ".join(d.describe() for d in c.com_offset),
        "wheel_radius_scale": c.wheel_radius_scale.describe(),
        "payload_kg": f"{c.payload_mass.describe()} at {c.payload_frame}",
        "noise_scale": c.noise_scale.describe(),
        "delay_steps": c.delay_steps.describe(),
        "dropout": c.dropout.describe(),
        "latency_known": "yes: each run's controller is told its drawn delay and predicts over it"
        if c.latency_known
        else "no: the controller is not told the delay",
        "controller_model": "the plant's own (an oracle: mismatch, payload and friction known)"
        if c.controller_model == "plant"
        else "the robot file's (the mismatch unknown)",
        "estimator": ", ".join(
            part
            for part in (
                None if c.estimate_friction is None else f"friction estimate {'on' if c.estimate_friction else 'off'}",
                None if c.velocity_noise is None else f"told the sensor's velocity noise σ_ν = {c.velocity_noise:g}",
                None if c.observer is None else f"state observer {'on' if c.observer else 'off'}",
                None if c.adaptation is None else f"inertial adaptation {'on' if c.adaptation else 'off'}",
                None if c.identify_delay is None else f"latency identification {'on' if c.identify_delay else 'off'}",
            )
            if part
        )
        or "the scenario's",
        **({"joint_friction": joint_friction_text(c)} if c.draws_joint_friction else {}),
        "pushes": (
            f"{push.count} x impulse {push.impulse_ns.describe()} N·s over {push.duration_s.describe()} s at "
            f"t {push.time_s.describe()} s, direction {push.direction}, on {push.body}"
        )
        if push.count
        else "none",
    }


def joint_friction_text(c: Campaign) -> str:
    """The joint friction's distributions and who knows it, in words."""
    wheels = f"each wheel {c.wheel_damping.describe()} N·m·s/rad, {c.wheel_friction.describe()} N·m Coulomb"
    if c.arm_friction_share is not None:
        arms = f"each arm joint {c.arm_friction_share:g} x the wheels'"
    else:
        arms = f"each arm joint {c.arm_damping.describe()} N·m·s/rad, {c.arm_friction.describe()} N·m"
    who = (
        "in the robot's URDF: both plants apply it, the controller models it"
        if c.friction_known
        else "the plant's only: the controller's model does not have it"
    )
    return f"{wheels}; {arms}; {who}"


CSV_COLUMNS = (
    "index",
    "scenario",
    "run_seed",
    "status",
    "success",
    "tracking_rms_m",
    "tracking_max_m",
    "wheel_at_limit",
    "arm_at_limit",
    "static_load",
    "way_load",
    "mass_scale",
    "inertia_scale",
    "com_offset_x_m",
    "com_offset_y_m",
    "com_offset_z_m",
    "wheel_radius_scale",
    "payload_kg",
    "noise_scale",
    "delay_steps",
    "latency_steps",
    "latency_identified",
    "dropout",
    "push_impulse_ns",
    "push_time_s",
    "push_direction",
    "wheel_damping",
    "wheel_friction",
    "arm_damping",
    "arm_friction",
    "wall_s",
    "message",
)


def format_table(agg: dict[str, Any]) -> str:
    """The aggregate as a few terminal lines."""

    def mm(x: float | None) -> str:
        return "n/a" if x is None else f"{1e3 * x:.1f}"

    rate = agg["success_rate"]
    lines = [
        f"{agg['campaign']}: {agg['successes']}/{agg['done']} runs succeeded "
        f"({'n/a' if rate is None else f'{100 * rate:.1f} %'}) on the {agg['plant']} plant, "
        f"base seed {agg['base_seed']}",
        f"  latency known to the controller: {'yes' if agg.get('latency_known') else 'no'}"
        + (", controller on each plant's own model (an oracle)" if agg.get("controller_model") == "plant" else ""),
        *(
            ["  by scenario: " + ", ".join(f"{k} {v['successes']}/{v['done']}" for k, v in agg["by_scenario"].items())]
            + ([f"  fell: {agg['falls']}"] if agg.get("falls") else [])
            if agg.get("by_scenario")
            else []
        ),
        f"  {'tracking error [mm]':24s} {'p50':>8s} {'p90':>8s} {'p99':>8s} {'max':>8s}",
        "  (of the successful runs)",
    ]
    for key, label in (("tracking_rms_m", "RMS after transient"), ("tracking_max_m", "max after transient")):
        p = agg[key]
        lines.append(f"  {label:24s} {mm(p['p50']):>8s} {mm(p['p90']):>8s} {mm(p['p99']):>8s} {mm(p['max']):>8s}")
    if agg["worst"] is not None:
        w = agg["worst"]
        lines.append(
            f"  worst successful run: #{w['index']} (seed {w['run_seed']}), max error {mm(w['tracking_max_m'])} mm"
        )
    if agg["failures"]:
        lines.append(f"  failures ({len(agg['failures'])}):")
        for f in agg["failures"][:20]:
            lines.append(f"    #{f['index']} seed {f['run_seed']}: {f['status']} {f['message']}")
        if len(agg["failures"]) > 20:
            lines.append(f"    ... {len(agg['failures']) - 20} more in summary.json")
    return "\n".join(lines)


def format_markdown(agg: dict[str, Any]) -> str:
    """The aggregate as a markdown report."""

    def mm(x: float | None) -> str:
        return "n/a" if x is None else f"{1e3 * x:.1f}"

    rate = agg["success_rate"]
    out = [
        f"# Campaign {agg['campaign']}",
        "",
        f"Plant **{agg['plant']}**, scenarios {', '.join(agg['scenarios'])}, base seed {agg['base_seed']}, "
        f"{agg['done']} of {agg['runs']} runs done. Latency known to the controller: "
        f"**{'yes' if agg.get('latency_known') else 'no'}**.",
        "",
        f"**Success rate: {agg['successes']}/{agg['done']} = {'n/a' if rate is None else f'{100 * rate:.1f} %'}**"
        + (f", {agg['falls']} fell" if agg.get("falls") is not None else ""),
        "",
        *(
            ["| scenario | runs done | successes | fell |", "| --- | --- | --- | --- |"]
            + [f"| {k} | {v['done']} | {v['successes']} | {v['falls']} |" for k, v in agg["by_scenario"].items()]
            + [""]
            if agg.get("by_scenario")
            else []
        ),
        "| parameter | distribution |",
        "| --- | --- |",
        *[f"| {k} | {v} |" for k, v in agg["distributions"].items()],
        "",
        "Tracking error of the successful runs after the transient [mm]:",
        "",
        "| | p50 | p90 | p99 | max |",
        "| --- | --- | --- | --- | --- |",
    ]
    for key, label in (("tracking_rms_m", "RMS"), ("tracking_max_m", "max")):
        p = agg[key]
        out.append(f"| {label} | {mm(p['p50'])} | {mm(p['p90'])} | {mm(p['p99'])} | {mm(p['max'])} |")
    if agg["worst"] is not None:
        w = agg["worst"]
        out += [
            "",
            f"Worst successful run: #{w['index']} (seed {w['run_seed']}), max error {mm(w['tracking_max_m'])} mm:",
            "",
            f"    {w['command']}",
        ]
    out += ["", f"Failures: {len(agg['failures'])}", ""]
    if agg["failures"]:
        out += [
            "Wheels / arms at τ_M: the largest share of the run a wheel / an arm joint spent at its torque"
            " limit (a run with its wheels at the limit much of the time asked more than the motors have)."
            " ℓ (arm tasks): the least static load of the path on the run's plant, the largest share of a torque"
            " limit that the best posture needs at the path's worst point (wipmpc/experiments/feasibility.py);"
            " ℓ ≥ 1: no posture holds that point within the limits, whatever the controller does."
            " ℓ_way: the least largest load of a way at rest from the start posture onto the path"
            " (wipmpc.experiments.feasibility.way_load); ℓ_way ≥ 1: only a swing gets the arm there."
            " Both count a joint resting on a stop that its weight presses it into as loading its motor with nothing.",
            "",
            "| run | seed | status | why | impulse [N·s] | wheels / arms at τ_M [%] | ℓ | ℓ_way | command |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for f in agg["failures"]:
            impulse = (f.get("sampled") or {}).get("push_impulse_ns")
            shares = (f.get("wheel_at_limit"), f.get("arm_at_limit"))
            share = "/".join("" if x is None else f"{100 * x:.0f}" for x in shares)
            load, way = f.get("static_load"), f.get("way_load")
            shown = "" if load is None else f"{load:.2f}"
            way_shown = "" if way is None else f"{way:.2f}"
            out.append(
                f"| {f['index']} | {f['run_seed']} | {f['status']} | {markdown_cell(f['message'])} | "
                f"{'' if impulse is None else f'{impulse:.2f}'} | {share} | {shown} | {way_shown} | `{f['command']}` |"
            )
    return "\n".join(out) + "\n"


def write_tables(campaign: Campaign, records: dict[int, dict[str, Any]], agg: dict[str, Any], out: Path) -> list[Path]:
    """results.csv (one row per run), summary.json and results.md, each written atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in records.values():
        writer.writerow({**(r.get("sampled") or {}), **{k: r.get(k) for k in CSV_COLUMNS if k in r}})
    paths = [out / "results.csv", out / "summary.json", out / "results.md"]
    write_text_atomic(paths[0], buf.getvalue())
    write_json_atomic(paths[1], agg)
    write_text_atomic(paths[2], format_markdown(agg))
    return paths


def deterministic_view(record: dict[str, Any]) -> dict[str, Any]:
    """A record without its wall-clock field, for comparing runs across executors."""
    return {k: v for k, v in record.items() if k != "wall_s"}
