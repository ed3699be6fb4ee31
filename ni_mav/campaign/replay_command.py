"""``ni-mav sim --campaign FILE --seed S [--controller NAME]``: one campaign run alone.

The seed fixes the run's draws and its sensor noise (:mod:`ni_mav.campaign.distribution`), so
the metrics printed here are the campaign row's, to the last digit; the plot shows the run.
"""

from __future__ import annotations

import sys
from pathlib import Path


def replay_command(args) -> int:
    from ni_mav.campaign.distribution import load_campaign
    from ni_mav.campaign.executor import cluster_extra_missing

    if cluster_extra_missing("ni-mav sim"):
        return 3
    if args.seed is None:
        print("ni-mav sim: --campaign needs --seed (the run's seed column)", file=sys.stderr)
        return 2
    spec = load_campaign(args.campaign)
    controller = args.controller or spec.controllers[0]
    if controller not in spec.controllers:
        print(f"ni-mav sim: --controller {controller!r}: the campaign flies "
              f"{', '.join(spec.controllers)}", file=sys.stderr)
        return 2
    from ni_mav.campaign.runner import replay

    draws, metrics, run = replay(spec, controller, args.seed)
    print(f"ni-mav sim: campaign {spec.source}, seed {args.seed}, {controller}")
    print("  drawn: " + ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}"
                                  for k, v in draws.items()))
    print("  metrics: " + ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}"
                                    for k, v in metrics.items()))
    if args.json:
        from ni_mav.bench.table import write_json

        write_json(args.json, {"seed": args.seed, "controller": controller, "draws": draws,
                               "metrics": metrics})
    if not args.no_plot:
        from ni_mav.campaign.plots import plot_replay

        path = plot_replay(run, args.seed, controller,
                           Path(args.plot or f"sim-campaign-{args.seed}-{controller}.png"))
        print(f"plot: {path}")
    return 1 if metrics["diverged"] else 0
