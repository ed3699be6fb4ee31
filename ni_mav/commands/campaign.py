"""``ni-mav campaign [FILE] --runs N --out DIR``: Monte Carlo robustness campaigns on Dask.

See :mod:`ni_mav.campaign.distribution` (the file), :mod:`ni_mav.campaign.executor` (Dask,
Parquet, resume) and :mod:`ni_mav.campaign.summary` (the tables).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

HELP = """\
Fly N randomised runs of each controller offline and say how often each settles, how badly
each fails, and which draws break it.

Every run draws a vehicle and its conditions from the campaign file's distributions (mass,
inertia, motor lag and mismatch, centre of gravity, latency, attitude and gyro noise, gyro bias,
disturbance and gust sizes, a failing gyro in a share of the runs) and flies the file's
scenario (a step, a torque step, a gust) with each controller: the same draws and the same noise
for all, so the comparison is paired. Runs are flown in batches by a compiled closed loop (the
built-in plant and the service's actuator path at 1 kHz physics; the first start compiles it,
about 30 s, then it is cached).

Where it runs: by default an embedded Dask LocalCluster on this machine (one worker per core,
127.0.0.1). --scheduler tcp://HOST:8786 sends the same tasks to a running Dask cluster:
  dask scheduler                          on one machine (port 8786)
  dask worker tcp://HOST:8786 --nthreads 1 --nworkers auto     on each machine
(every worker needs ni-mav installed with the [cluster] extra, and the campaign's service config
as a packaged name or at the same path). dask-jobqueue (SLURM, PBS) and dask-kubernetes start
the same scheduler and workers on a batch system or a Kubernetes cluster.

Results: DIR/runs/part-*.parquet, one row per (run, controller) with its index, seed, every
drawn parameter and the metrics (settling_time_s, overshoot_pct, steady_error_deg,
peak_error_deg, final_error_deg, saturation_s, diverged, diverged_at_s, success); then
DIR/summary.md and DIR/summary.json (success rates, percentiles, the worst runs with their
seeds) and, with --plots, PNGs. Parts are written as batches finish: an interrupted campaign
(Ctrl-C, SIGTERM, a lost worker) continues where it stopped when started again with the same
DIR, and a larger --runs extends a finished one. One run alone, by its seed:
  ni-mav sim --campaign FILE --seed SEED --controller ni

Needs the [cluster] extra: pip install 'ni-mav[cluster]'.

examples:
  ni-mav campaign --runs 1000 --out f450                 the default F450 campaign, here
  ni-mav campaign my-campaign.toml --runs 100000 --out big --plots --failure-map mass_scale,latency_ms
  ni-mav campaign --runs 100000 --out big --scheduler tcp://10.0.0.2:8786
  ni-mav campaign --summary big                          the tables again, no flying

exit status: 0 done, 1 a batch failed, 2 usage or campaign-file error, 3 the [cluster] extra is
missing.
"""


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("campaign", help="Monte Carlo robustness campaigns on Dask",
                                   description=HELP,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", nargs="?", help="campaign TOML (default: the packaged "
                                                "configs/campaign-f450.toml)")
    parser.add_argument("--runs", type=int, default=1000, metavar="N",
                        help="runs per controller (default 1000)")
    parser.add_argument("--out", metavar="DIR", help="results directory (required to fly)")
    parser.add_argument("--batch", type=int, default=250, metavar="B",
                        help="runs per Dask task (default 250)")
    parser.add_argument("--workers", type=int, metavar="W",
                        help="LocalCluster worker processes (default: one per core)")
    parser.add_argument("--scheduler", metavar="URL",
                        help="a running Dask scheduler, e.g. tcp://10.0.0.2:8786")
    parser.add_argument("--controllers", metavar="A,B",
                        help="override the file's controllers (ni, ni-raw, ni-integral, px4, px4-tuned)")
    parser.add_argument("--plots", action="store_true", help="also write PNG plots into DIR")
    parser.add_argument("--failure-map", metavar="X,Y",
                        help="with --plots: the two parameters of the failure map "
                             "(default mass_scale,latency_ms)")
    parser.add_argument("--summary", metavar="DIR", help="only summarise the results in DIR")
    parser.set_defaults(handler=run)


def run(args) -> int:
    from ni_mav.campaign.executor import cluster_extra_missing

    if cluster_extra_missing("ni-mav campaign"):
        return 3
    if args.summary:
        return _summarise(Path(args.summary), args.plots, args.failure_map, None)
    if not args.out:
        print("ni-mav campaign: --out DIR is required (where the results go)", file=sys.stderr)
        return 2
    if args.runs < 1 or args.batch < 1:
        print("ni-mav campaign: --runs and --batch must be at least 1", file=sys.stderr)
        return 2
    spec = _spec(args)
    out = Path(args.out)
    return _fly(spec, out, args) or _summarise(out, args.plots, args.failure_map,
                                               getattr(args, "_wall", None))


def _spec(args):
    import dataclasses
    from importlib import resources

    from ni_mav.campaign.distribution import CONTROLLERS, load_campaign
    from ni_mav.errors import ConfigError

    path = args.file or str(resources.files("ni_mav.configs").joinpath("campaign-f450.toml"))
    spec = load_campaign(path)
    if args.controllers:
        names = tuple(n.strip() for n in args.controllers.split(",") if n.strip())
        if not names or any(n not in CONTROLLERS for n in names):
            raise ConfigError("--controllers", "controllers", args.controllers,
                              "names out of " + ", ".join(CONTROLLERS))
        spec = dataclasses.replace(spec, controllers=names)
    return spec


def _fly(spec, out: Path, args) -> int:
    from ni_mav.bench.table import ProgressBar
    from ni_mav.campaign.executor import CampaignError, run_campaign

    total = args.runs * len(spec.controllers)
    print(f"ni-mav campaign: {spec.source}, {args.runs} runs x {', '.join(spec.controllers)} "
          f"({total} runs, batches of {args.batch}) on "
          f"{args.scheduler or 'a LocalCluster on this machine'} -> {out}", file=sys.stderr)
    bar = ProgressBar(total, "campaign")
    last = [0]

    def progress(done, todo):
        bar.total = max(1, todo)
        bar.advance(done - last[0], note=f"{done}/{todo} runs")
        last[0] = done

    previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    started = time.perf_counter()
    try:
        result = run_campaign(spec, out, args.runs, args.batch, args.scheduler, args.workers,
                              progress)
    except CampaignError as exc:
        print(f"ni-mav campaign: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\nni-mav campaign: interrupted; the batches written so far are in {out}; run the "
              "same command again to continue", file=sys.stderr)
        return 130
    except Exception as exc:            # a batch raised on a worker: the parts so far are kept
        print(f"ni-mav campaign: a batch failed: {type(exc).__name__}: {exc}; the batches "
              f"written so far are in {out}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
        bar.close()
    args._wall = time.perf_counter() - started
    rate = result["runs"] / args._wall if args._wall > 0 else 0.0
    print(f"ni-mav campaign: flew {result['runs']} runs in {result['batches']} batches "
          f"({result['skipped']} parts already there) in {args._wall:.1f} s: {rate:.0f} runs/s",
          file=sys.stderr)
    return 0


def _sigterm_as_interrupt(signum, frame):
    raise KeyboardInterrupt


def _summarise(out: Path, plots: bool, failure_map: str | None, wall_s) -> int:
    from ni_mav.bench.table import write_json
    from ni_mav.campaign.executor import CampaignError, read_results
    from ni_mav.campaign.summary import summarise, summary_markdown

    try:
        columns = read_results(out)
    except CampaignError as exc:
        print(f"ni-mav campaign: {exc}", file=sys.stderr)
        return 2
    manifest = json.loads((out / "manifest.json").read_text())
    summary = summarise(columns, manifest["campaign_file"])
    summary["wall_s"] = wall_s
    text = summary_markdown(summary, wall_s)
    (out / "summary.md").write_text(text + "\n")
    write_json(out / "summary.json", summary)
    print(text)
    if plots:
        from ni_mav.campaign import plots as campaign_plots

        names = [n.strip() for n in (failure_map or "mass_scale,latency_ms").split(",")]
        numeric = [n for n in columns if columns[n].dtype.kind == "f"]
        if len(names) != 2 or any(n not in numeric for n in names):
            print(f"ni-mav campaign: --failure-map {failure_map!r}: two of {', '.join(numeric)}",
                  file=sys.stderr)
            return 2
        x, y = names
        for path in (campaign_plots.plot_histograms(columns, out / "histograms.png"),
                     campaign_plots.plot_parameters(columns, out / "parameters.png"),
                     campaign_plots.plot_failure_map(columns, x, y, out / "failure-map.png")):
            print(f"plot: {path}", file=sys.stderr)
    return 0
