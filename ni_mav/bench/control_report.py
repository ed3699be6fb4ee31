"""Reports of ``ni-mav bench control``: Markdown tables, the NI targets, JSON, overlay plots.

Metrics come from :class:`sitl.harness.harness.RunMetrics` on the true attitude of the case's axis, from
the step (or disturbance) on, in SI; this module converts to degrees and percent for people.

* :func:`summary_table` - one row per case, one column per controller, the headline metric:
  step cases ``settling [s] / overshoot [%]``, tracking ``RMS error [deg]``, disturbance
  ``steady-state / peak error [deg]``; ``DIVERGED`` when the run blew up.
* :func:`detail_table` - one table per case, every metric, one row per controller.
* :func:`target_checks` - the NI law (``ni``, ``ni-rates``) against the project's targets, beside
  ``px4-tuned``.
"""

from __future__ import annotations

import math
from pathlib import Path

from ni_mav.bench.table import Column, format_value, markdown_table, records_table

DEG = math.degrees(1.0)

#: The control-quality targets (built-in F450, default sensor model) per controller: 20 deg roll
#: step 2 % settling [s] and overshoot (fraction), the largest error from 2 s after the 0.2 N m
#: torque step on [rad] (None: no target), and settling in every case run.
TARGETS = {"ni": (0.35, 0.05, math.radians(0.3)), "ni-rates": (0.5, 0.05, None)}
#: The peer whose value each target row shows beside the NI law's.
PEER = "px4-tuned"


def _metric(record: dict, key: str):
    return record["metrics"].get(key)


def headline(record: dict | None) -> str:
    """The one-cell summary of a record (see the module docstring)."""
    if record is None:
        return "-"
    if record["diverged"]:
        return "DIVERGED"
    kind = record["metrics"]["kind"]
    if kind == "step":
        settle = _metric(record, "settling_time")
        overshoot = format_value(_metric(record, "overshoot"), 100.0, "{:.0f}%")
        return f"{'unsettled' if settle is None else f'{settle:.2f} s'} / {overshoot}"
    if kind == "tracking":
        return f"RMS {format_value(_metric(record, 'rms_error'), DEG, '{:.2f}')} deg"
    steady = format_value(_metric(record, "steady_state_error"), DEG, "{:+.2f}")
    peak = format_value(_metric(record, "peak_error"), DEG, "{:.2f}")
    return f"{steady} / {peak} deg"


def summary_table(result) -> str:
    """Cases x controllers, the headline metric per cell."""
    rows = [[case.name, case.label] + [headline(result.record(case.name, c))
                                       for c in result.controllers]
            for case in result.cases]
    return markdown_table(["case", "what"] + list(result.controllers), rows,
                          align=["l", "l"] + ["r"] * len(result.controllers))


DETAIL_COLUMNS = (
    Column("controller", "controller"),
    Column("rise [s]", lambda r: _metric(r, "rise_time")),
    Column("settle 2% [s]", lambda r: _metric(r, "settling_time")),
    Column("overshoot [%]", lambda r: _metric(r, "overshoot"), 100.0, "{:.1f}"),
    Column("ss error [deg]", lambda r: _metric(r, "steady_state_error"), DEG, "{:+.3f}"),
    Column("RMS error [deg]", lambda r: _metric(r, "rms_error"), DEG, "{:.3f}"),
    Column("peak error [deg]", lambda r: _metric(r, "peak_error"), DEG, "{:.2f}"),
    Column("peak torque [N m]", lambda r: _metric(r, "peak_torque")),
    Column("saturated [s]", lambda r: _metric(r, "time_in_saturation")),
    Column("effort [N2m2s]", lambda r: _metric(r, "control_effort"), 1.0, "{:.4f}"),
    Column("settle/bound", lambda r: _metric(r, "settling_ratio"), 1.0, "{:.2f}"),
    Column("diverged", "diverged"),
)


def detail_table(result, case) -> str:
    """Every metric of one case, one row per controller."""
    records = [r for r in (result.record(case.name, c) for c in result.controllers) if r]
    return records_table(records, DETAIL_COLUMNS)


def full_report(result, meta: dict, checks: list[dict]) -> str:
    """The whole Markdown report printed on stdout."""
    lines = [f"# ni-mav bench control ({meta['plant']} plant)", "",
             f"config `{meta['config']}` (certified: {meta['certified']}), sensors: "
             f"{meta['sensors']}, physics {meta['physics_rate_hz']:g} Hz, seed {meta['seed']}; "
             f"{meta['runs']} runs in {result.wall_time_s:.0f} s on {result.workers} worker(s).",
             "", "Headline per cell: step `settling 2% / overshoot`, tracking `RMS error`, "
             "disturbance `steady-state / peak error`.", "", summary_table(result), ""]
    if checks:
        lines += ["## Targets", "", target_table(checks), ""]
    for case in result.cases:
        bound = _bound(result, case)
        lines += [f"## {case.name}: {case.label}" + (f" (time-optimal bound {bound:.3f} s)"
                                                      if bound else ""), "",
                  detail_table(result, case), ""]
    return "\n".join(lines)


def _bound(result, case) -> float | None:
    for controller in result.controllers:
        record = result.record(case.name, controller)
        if record and record["metrics"].get("time_optimal_bound"):
            return record["metrics"]["time_optimal_bound"]
    return None


# ------------------------------------------------------------------------------------ targets
def target_checks(result) -> list[dict]:
    """The NI controllers of :data:`TARGETS` that were run against their targets, for the cases
    that were run; each row also carries :data:`PEER`'s value when it was run."""
    checks = []
    for controller, (settling, overshoot, late_error) in TARGETS.items():
        if controller not in result.controllers:
            continue
        rows = _controller_checks(result, controller, settling, overshoot, late_error)
        for row in rows:
            row["controller"] = controller
            row["target"] = f"{controller}: {row['target']}"
        checks += rows
    return checks


def _controller_checks(result, controller, settling, overshoot, late_error) -> list[dict]:
    checks = []
    peer = PEER if PEER in result.controllers else None
    roll = result.record("roll-step", controller)
    if roll is not None:
        checks.append(_check("20 deg roll step: 2% settling", _metric(roll, "settling_time"),
                             settling, "s", 1.0, "{:.3f}",
                             _peer(result, peer, "roll-step", "settling_time")))
        checks.append(_check("20 deg roll step: overshoot", _metric(roll, "overshoot"),
                             overshoot, "%", 100.0, "{:.1f}",
                             _peer(result, peer, "roll-step", "overshoot")))
    disturbance = result.record("disturbance-step", controller)
    if disturbance is not None and late_error is not None:
        checks.append(_check("0.2 N m torque step: largest |error| from 2 s after it",
                             _metric(disturbance, "late_error"), late_error, "deg", DEG, "{:.2f}",
                             _peer(result, peer, "disturbance-step", "late_error")))
    records = [result.record(case.name, controller) for case in result.cases]
    failing = [r["scenario"] for r in records if r and _unsettled(r)]
    checks.append({"target": f"settles in every case run ({len(records)})",
                   "value": "not: " + ", ".join(failing) if failing else "all settle",
                   "limit": "no divergence, every step settles", "passed": not failing,
                   "peer": _peer_settles(result, peer)})
    return checks


def _unsettled(record: dict) -> bool:
    """A run that diverged, or a step that never settled."""
    return record["diverged"] or (record["metrics"]["kind"] == "step"
                                  and record["metrics"].get("settling_time") is None)


def _peer(result, peer, case: str, key: str):
    record = result.record(case, peer) if peer else None
    return None if record is None else _metric(record, key)


def _peer_settles(result, peer) -> str:
    if peer is None:
        return "-"
    failing = [c.name for c in result.cases
               if (r := result.record(c.name, peer)) is not None and _unsettled(r)]
    return "not: " + ", ".join(failing) if failing else "all settle"


def _check(name: str, value, limit: float, unit: str, scale: float, fmt: str,
           peer=None) -> dict:
    passed = value is not None and value <= limit
    return {"target": name, "value": format_value(value, scale, fmt) + f" {unit}"
            if value is not None else "not settled",
            "limit": f"<= {format_value(limit, scale, fmt)} {unit}", "passed": passed,
            "value_si": value, "limit_si": limit,
            "peer": "-" if peer is None else format_value(peer, scale, fmt) + f" {unit}"}


def target_table(checks: list[dict]) -> str:
    """Markdown table of :func:`target_checks`."""
    return markdown_table(["target", "measured", "limit", "met", PEER],
                          [[c["target"], c["value"], c["limit"], "yes" if c["passed"] else "NO",
                            c.get("peer", "-")] for c in checks], align=["l", "r", "l", "l", "r"])


# -------------------------------------------------------------------------------------- JSON
def to_json(result, meta: dict, checks: list[dict]) -> dict:
    """JSON document of a bench run (curves left out)."""
    return {"meta": meta, "controllers": result.controllers,
            "cases": [{"name": c.name, "family": c.family, "label": c.label,
                       "description": c.scenario.description, "axis": c.scenario.axis_name,
                       "kind": c.scenario.kind} for c in result.cases],
            "results": [{k: v for k, v in r.items() if k != "curves"} for r in result.records],
            "targets": checks, "wall_time_s": result.wall_time_s, "workers": result.workers}


# -------------------------------------------------------------------------------------- plots
def plot_cases(result, directory: str | Path) -> list[Path]:
    """One PNG per case with every controller overlaid: the axis angle and its torque."""
    from matplotlib.figure import Figure

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for case in result.cases:
        figure = Figure(figsize=(10.0, 7.0), layout="constrained")
        angle_ax, torque_ax = figure.subplots(2, 1, sharex=True)
        reference_drawn = False
        for controller in result.controllers:
            record = result.record(case.name, controller)
            if record is None or "curves" not in record:
                continue
            curves = record["curves"]
            if not reference_drawn:
                angle_ax.plot(curves["t"], curves["reference"] * DEG, "k--", lw=1.0,
                              label="reference")
                for sign in (1, -1):
                    torque_ax.axhline(sign * curves["limit"], color="tab:red", lw=0.7, ls=":")
                reference_drawn = True
            label = controller + (" (diverged)" if record["diverged"] else "")
            angle_ax.plot(curves["t"], curves["true"] * DEG, lw=1.2, label=label)
            torque_ax.plot(curves["t"], curves["torque"], lw=0.9, label=label)
        axis = case.scenario.axis_name
        angle_ax.set_ylabel(f"true {axis} [deg]")
        torque_ax.set_ylabel(f"{axis} torque command [N m]")
        torque_ax.set_xlabel("time [s]")
        for ax in (angle_ax, torque_ax):
            ax.grid(True, alpha=0.3)
        angle_ax.legend(loc="best", fontsize="small")
        figure.suptitle(f"{case.name}: {case.label}")
        path = directory / f"{case.name}.png"
        figure.savefig(path, dpi=100, format="png")
        paths.append(path)
    return paths
