"""A campaign's summary: success rates, percentiles and the worst runs, as Markdown and JSON.

Per controller: runs, success and divergence rates; p50 / p95 / p99 / max of the settling time
(settled runs), overshoot, peak error after the events, final error and saturation time; and the
worst runs (diverged first, then by peak error) with their seeds and the command that replays
each alone. Then, for every pair with the NI law, the runs one controller passed and the other
failed (the draws are the same for all, so the comparison is paired).
"""

from __future__ import annotations

import numpy as np

#: Metrics of the percentile table: column -> (label, unit).
PERCENTILE_METRICS = {
    "settling_time_s": ("settling", "s"),
    "overshoot_pct": ("overshoot", "%"),
    "peak_error_deg": ("peak error", "deg"),
    "final_error_deg": ("final error", "deg"),
    "saturation_s": ("saturated", "s"),
}
PERCENTILES = (50, 95, 99, 100)
WORST = 5


def summarise(columns: dict, campaign_file: str) -> dict:
    """The summary of :func:`ni_mav.campaign.executor.read_results` columns (JSON-ready)."""
    controllers = [c for c in dict.fromkeys(columns["controller"].tolist())]
    out = {"campaign": campaign_file, "controllers": {}}
    for name in controllers:
        rows = columns["controller"] == name
        runs = int(np.count_nonzero(rows))
        success = columns["success"][rows].astype(bool)
        diverged = columns["diverged"][rows].astype(bool)
        entry = {"runs": runs, "success_pct": 100.0 * success.mean(),
                 "diverged_pct": 100.0 * diverged.mean(), "percentiles": {},
                 "worst": _worst(columns, rows, campaign_file, name)}
        for metric in PERCENTILE_METRICS:
            values = columns[metric][rows].astype(float)
            values = values[np.isfinite(values)]
            entry["percentiles"][metric] = {f"p{p}": (float(np.percentile(values, p)) if values.size
                                                      else None) for p in PERCENTILES}
        wall = columns["wall_s"][rows].astype(float)
        entry["cpu_s_per_run"] = float(wall.mean())
        out["controllers"][name] = entry
    out["paired"] = _paired(columns, controllers)
    return out


def _worst(columns, rows, campaign_file, controller) -> list[dict]:
    index = np.flatnonzero(rows)
    diverged = columns["diverged"][index].astype(bool)
    peak = np.nan_to_num(columns["peak_error_deg"][index].astype(float), nan=0.0)
    failed = ~columns["success"][index].astype(bool)
    order = np.lexsort((-peak, ~failed, ~diverged))[:WORST]
    worst = []
    for k in index[order]:
        seed = int(columns["seed"][k])
        worst.append({"run": int(columns["run"][k]), "seed": seed,
                      "success": bool(columns["success"][k]), "diverged": bool(columns["diverged"][k]),
                      "peak_error_deg": _finite(columns["peak_error_deg"][k]),
                      "settling_time_s": _finite(columns["settling_time_s"][k]),
                      "final_error_deg": _finite(columns["final_error_deg"][k]),
                      "replay": f"ni-mav sim --campaign {campaign_file} --seed {seed} "
                                f"--controller {controller}"})
    return worst


def _paired(columns, controllers) -> list[dict]:
    if "ni" not in controllers:
        return []
    success = {}
    for name in controllers:
        rows = columns["controller"] == name
        success[name] = dict(zip(columns["run"][rows].tolist(), columns["success"][rows].tolist()))
    pairs = []
    for other in controllers:
        if other == "ni":
            continue
        common = sorted(set(success["ni"]) & set(success[other]))
        ni = np.array([success["ni"][r] for r in common], dtype=bool)
        them = np.array([success[other][r] for r in common], dtype=bool)
        pairs.append({"against": other, "runs": len(common),
                      "ni_only": int(np.count_nonzero(ni & ~them)),
                      "other_only": int(np.count_nonzero(~ni & them)),
                      "both_failed": int(np.count_nonzero(~ni & ~them))})
    return pairs


def _finite(value) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


def summary_markdown(summary: dict, wall_s: float | None = None) -> str:
    """The summary as Markdown tables."""
    lines = ["| controller | runs | success | diverged | " + " | ".join(
        f"{label} p50 / p95 / p99 / max [{unit}]" for label, unit in PERCENTILE_METRICS.values())
        + " |", "| :-- | --: | --: | --: | " + " | ".join("--:" for _ in PERCENTILE_METRICS) + " |"]
    for name, entry in summary["controllers"].items():
        cells = []
        for metric in PERCENTILE_METRICS:
            values = entry["percentiles"][metric]
            cells.append(" / ".join("-" if values[f"p{p}"] is None else f"{values[f'p{p}']:.3g}"
                                    for p in PERCENTILES))
        lines.append(f"| {name} | {entry['runs']} | {entry['success_pct']:.2f} % | "
                     f"{entry['diverged_pct']:.2f} % | " + " | ".join(cells) + " |")
    if summary["paired"]:
        lines += ["", "| paired with ni | runs | only ni succeeded | only it succeeded | both failed |",
                  "| :-- | --: | --: | --: | --: |"]
        lines += [f"| {p['against']} | {p['runs']} | {p['ni_only']} | {p['other_only']} | "
                  f"{p['both_failed']} |" for p in summary["paired"]]
    for name, entry in summary["controllers"].items():
        lines += ["", f"worst runs of {name}:"]
        for w in entry["worst"]:
            state = "diverged" if w["diverged"] else ("ok" if w["success"] else "failed")
            peak = "-" if w["peak_error_deg"] is None else f"{w['peak_error_deg']:.2f} deg"
            lines.append(f"  run {w['run']} seed {w['seed']}: {state}, peak error {peak}; "
                         f"replay: {w['replay']}")
    if wall_s is not None:
        lines += ["", f"wall time {wall_s:.1f} s"]
    return "\n".join(lines)
