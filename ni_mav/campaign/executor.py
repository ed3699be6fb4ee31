"""Run a campaign's batches on Dask and stream their results into Parquet parts as they finish.

By default an embedded ``dask.distributed.LocalCluster`` on this machine (one single-threaded
worker process per core, bound to 127.0.0.1, no dashboard); with ``scheduler="tcp://HOST:8786"``
the same tasks go to an existing Dask cluster (``dask scheduler`` + ``dask worker``, or one from
dask-jobqueue / dask-kubernetes). A task is one batch of runs of one controller
(:func:`ni_mav.campaign.runner.run_batch`); its rows are written to
``OUT/runs/part-CONTROLLER-START-STOP.parquet`` the moment it comes back (written to a temporary
name, then renamed: an interruption never leaves half a part). Starting again on the same
``OUT`` skips the parts already there, so an interrupted campaign resumes where it stopped, and
a larger ``--runs`` extends a finished one.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

MISSING = ("ni-mav campaign needs the [cluster] extra (Dask, pyarrow and numba): "
           "pip install 'ni-mav[cluster]'  (from a source tree: pip install '.[cluster]')")
PARTS = "runs"


class CampaignError(RuntimeError):
    """A campaign cannot start or continue (missing extra, another campaign in ``OUT``)."""


def require_cluster_extra() -> None:
    """Raise :class:`CampaignError` with the install command when an extra package is missing."""
    for module in ("dask.distributed", "pyarrow.parquet", "numba"):
        try:
            __import__(module)
        except ImportError as exc:
            raise CampaignError(f"{MISSING} ({exc})") from None


def cluster_extra_missing(command: str) -> bool:
    """Print ``command``'s message naming the install command and return True when an extra
    package is missing (the callers exit 3)."""
    import sys

    try:
        require_cluster_extra()
    except CampaignError as exc:
        print(f"{command}: {exc}", file=sys.stderr)
        return True
    return False


@dataclass(frozen=True)
class Batch:
    """Runs ``start <= run < stop`` of one controller."""

    controller: str
    start: int
    stop: int

    @property
    def part_name(self) -> str:
        return f"part-{self.controller}-{self.start:07d}-{self.stop:07d}.parquet"


def plan(controllers, runs: int, batch: int, done: list[Batch]) -> list[Batch]:
    """The batches still to fly for ``runs`` runs of every controller, given the parts ``done``."""
    covered: dict[str, list[tuple[int, int]]] = {}
    for part in done:
        covered.setdefault(part.controller, []).append((part.start, part.stop))
    todo = []
    for controller in controllers:
        spans = sorted(covered.get(controller, []))
        for start in range(0, runs, batch):
            stop = min(start + batch, runs)
            for span_start, span_stop in spans:              # skip what a part already holds
                if span_start <= start < span_stop:
                    start = min(stop, span_stop)
            if start < stop:
                todo.append(Batch(controller, start, stop))
    return todo


def parts_done(out: Path) -> list[Batch]:
    """The parts already written in ``out``."""
    found = []
    for path in sorted((out / PARTS).glob("part-*.parquet")):
        name, start, stop = path.stem[len("part-"):].rsplit("-", 2)
        found.append(Batch(name, int(start), int(stop)))
    return found


def prepare_output(out: Path, spec, runs: int, batch: int) -> dict:
    """Create ``out`` (or check that it holds this campaign) and write its manifest."""
    digest = hashlib.sha256(spec.text.encode()).hexdigest()
    manifest_path = out / "manifest.json"
    if manifest_path.exists():
        manifest = json.loads(manifest_path.read_text())
        if manifest.get("campaign_sha256") != digest:
            raise CampaignError(f"{out} holds the results of another campaign file "
                                f"({manifest.get('campaign_file')}); choose another --out, or "
                                "delete it to start again")
    (out / PARTS).mkdir(parents=True, exist_ok=True)
    (out / "campaign.toml").write_text(spec.text)
    manifest = {"campaign_file": str(spec.source), "campaign_sha256": digest, "runs": runs,
                "batch": batch, "controllers": list(spec.controllers), "seed": spec.seed}
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def open_client(scheduler: str | None, workers: int | None):
    """``(client, cluster)``: a client of ``scheduler``, or of a new LocalCluster (then also
    returned, to close)."""
    from dask.distributed import Client, LocalCluster

    if not logging.getLogger().isEnabledFor(logging.INFO):     # quiet unless ni-mav -v
        logging.getLogger("distributed").setLevel(logging.WARNING)
    if scheduler:
        return Client(scheduler, timeout="30s"), None
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, host="127.0.0.1", dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def write_part(out: Path, batch: Batch, columns: dict) -> Path:
    """Write one batch's rows atomically (temporary name, then rename)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    target = out / PARTS / batch.part_name
    temporary = target.with_suffix(".tmp")
    pq.write_table(pa.table(columns), temporary)
    os.replace(temporary, target)
    return target


def run_campaign(spec, out: Path, runs: int, batch: int = 250, scheduler: str | None = None,
                 workers: int | None = None, progress=None) -> dict:
    """Fly every missing batch; returns ``{"batches": done now, "skipped": already there,
    "runs": rows written now}``. ``progress(runs_done_now, runs_total_now)`` after each batch."""
    from dask.distributed import as_completed

    from ni_mav.campaign.distribution import run_seed
    from ni_mav.campaign.runner import run_batch

    prepare_output(out, spec, runs, batch)
    done = parts_done(out)
    todo = plan(spec.controllers, runs, batch, done)
    total = sum(b.stop - b.start for b in todo)
    written = 0
    if not todo:
        return {"batches": 0, "skipped": len(done), "runs": 0, "runs_total": 0}
    client, cluster = open_client(scheduler, workers)
    try:
        futures = {}
        for item in todo:
            indices = list(range(item.start, item.stop))
            seeds = [run_seed(spec.seed, i) for i in indices]
            future = client.submit(run_batch, spec.text, str(spec.source), item.controller,
                                   indices, seeds, pure=False)
            futures[future] = item
        for future in as_completed(futures):
            item = futures[future]
            write_part(out, item, future.result())
            written += item.stop - item.start
            if progress is not None:
                progress(written, total)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return {"batches": len(todo), "skipped": len(done), "runs": written, "runs_total": total}


def read_results(out: Path) -> dict:
    """Every row in ``out`` as columns (numpy arrays), one row per (controller, run)."""
    import numpy as np
    import pyarrow.parquet as pq

    parts = sorted((out / PARTS).glob("part-*.parquet"))
    if not parts:
        raise CampaignError(f"{out} holds no results (no {PARTS}/part-*.parquet)")
    tables = [pq.read_table(p).to_pydict() for p in parts]
    columns = {name: np.concatenate([np.asarray(t[name]) for t in tables]) for name in tables[0]}
    key = np.char.add(columns["controller"].astype(str), np.char.mod("-%d", columns["run"]))
    _, first = np.unique(key, return_index=True)            # a run written twice counts once
    first.sort()
    return {name: values[first] for name, values in columns.items()}
