"""``ni-mav campaign`` end to end: 200 runs of two controllers on a LocalCluster bound to
127.0.0.1, replay of one run by its seed, resume after a SIGTERM, and the same campaign through
an explicitly started ``dask scheduler`` + 2 ``dask worker`` processes on loopback (which then
also run ``ni-mav tune --scheduler``).

The campaign is the shipped F450 one, shortened to 2.5 s of flight (every uncertain quantity,
the gyro fault in 10 % of the runs). Its runs are deterministic, so the three ways of flying it
must give the same rows to the last digit."""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("dask.distributed")
pytest.importorskip("numba")

from ni_mav.campaign.distribution import draw_run, load_campaign, parameter_columns  # noqa: E402
from ni_mav.campaign.executor import read_results  # noqa: E402

pytestmark = pytest.mark.integration

RUNS = 200
METRICS = ("settling_time_s", "overshoot_pct", "steady_error_deg", "peak_error_deg",
           "final_error_deg", "saturation_s", "diverged", "diverged_at_s", "success")


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory, repo_root):
    text = (repo_root / "configs" / "campaign-f450.toml").read_text()
    text = text.replace('controllers = ["ni", "ni-integral", "px4", "px4-tuned"]',
                        'controllers = ["ni", "px4"]')
    text = text.replace("duration_s = 6.0", "duration_s = 2.5")
    text = text.replace("disturbance_at_s = 3.0", "disturbance_at_s = 1.5")
    text = text.replace("gust_at_s = 4.5", "gust_at_s = 2.0")
    text = text.replace("gyro_fault_probability = 0.02", "gyro_fault_probability = 0.1")
    text = text.replace("gyro_fault_window_s = [1.0, 5.0]", "gyro_fault_window_s = [1.0, 1.4]")
    path = tmp_path_factory.mktemp("campaign") / "campaign.toml"
    path.write_text(text)
    return path


def _campaign(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "ni_mav", "campaign", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def local_results(campaign_file, tmp_path_factory):
    _compile_once(campaign_file)
    out = tmp_path_factory.mktemp("local")
    run = _campaign(campaign_file, "--runs", RUNS, "--batch", 50, "--workers", 2, "--out", out)
    assert run.returncode == 0, run.stdout + run.stderr
    return out, read_results(out), run


def test_the_parquet_rows_hold_every_run_its_draws_and_its_metrics(campaign_file, local_results):
    out, rows, run = local_results
    spec = load_campaign(campaign_file)
    assert len(rows["run"]) == 2 * RUNS
    for controller in ("ni", "px4"):
        mine = rows["controller"] == controller
        assert sorted(rows["run"][mine].tolist()) == list(range(RUNS))
    assert len(set(rows["seed"][rows["controller"] == "ni"].tolist())) == RUNS
    for name in parameter_columns() + list(METRICS):
        assert name in rows, name
    for k in (0, 57, 199):                                   # the row's draws are its seed's
        draws = draw_run(spec, int(rows["seed"][k]))
        for name, value in draws.items():
            assert rows[name][k] == value or (isinstance(value, float) and math.isinf(value)
                                              and math.isinf(rows[name][k])), name
    ni = rows["controller"] == "ni"
    faulty = rows["gyro_fault"] == "dead"
    assert 5 <= np.count_nonzero(faulty & ni) <= 40
    # PX4's cascade flies on the gyro: no run whose gyro died succeeds, most are lost outright;
    # the others mostly settle (its rate integrator takes the centre-of-gravity offsets)
    assert not rows["success"][faulty & ~ni].any()
    assert rows["diverged"][faulty & ~ni].mean() > 0.5
    assert rows["success"][~faulty & ~ni].mean() > 0.8
    # the NI law never reads the gyro: the same run without the fault flies identically
    seed = int(rows["seed"][np.flatnonzero(faulty & ni)[0]])
    with_fault, without = (_fly_one(spec, "ni", seed, fault) for fault in (True, False))
    np.testing.assert_array_equal(with_fault, without)
    assert not np.array_equal(*(_fly_one(spec, "px4", seed, fault) for fault in (True, False)))
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["controllers"]) == {"ni", "px4"}
    assert summary["controllers"]["px4"]["worst"][0]["diverged"]
    assert "success" in (out / "summary.md").read_text() and "worst runs of ni" in run.stdout


def test_one_run_replays_alone_by_its_seed(campaign_file, local_results, tmp_path):
    _, rows, _ = local_results
    k = int(np.flatnonzero((rows["controller"] == "px4") & (rows["gyro_fault"] == "dead"))[0])
    seed = int(rows["seed"][k])
    report = tmp_path / "replay.json"
    replay = subprocess.run([sys.executable, "-m", "ni_mav", "sim", "--campaign", str(campaign_file),
                             "--seed", str(seed), "--controller", "px4", "--json", str(report),
                             "--plot", str(tmp_path / "replay.png")],
                            capture_output=True, text=True, timeout=300)
    assert replay.returncode == 1, replay.stdout + replay.stderr     # it diverged
    metrics = json.loads(report.read_text())["metrics"]
    for name in METRICS:
        expected = rows[name][k]
        if isinstance(expected, (float, np.floating)) and not np.isfinite(expected):
            assert metrics[name] is None or not np.isfinite(metrics[name]), name
        else:
            assert metrics[name] == expected, name
    assert (tmp_path / "replay.png").stat().st_size > 10_000


def test_an_interrupted_campaign_resumes_to_the_same_rows(campaign_file, local_results, tmp_path):
    _, rows, _ = local_results
    out = tmp_path / "resumed"
    command = [sys.executable, "-m", "ni_mav", "campaign", str(campaign_file), "--runs", str(RUNS),
               "--batch", "10", "--workers", "1", "--out", str(out)]
    first = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 240.0
    while time.monotonic() < deadline and len(list((out / "runs").glob("*.parquet"))) < 3:
        time.sleep(0.1)
    first.send_signal(signal.SIGTERM)
    output, _ = first.communicate(timeout=120)
    parts = len(list((out / "runs").glob("*.parquet")))
    assert first.returncode == 130, output
    assert 3 <= parts < 2 * RUNS // 10, output               # interrupted midway
    assert not list((out / "runs").glob("*.tmp"))
    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"({parts} parts already there)" in again.stderr
    _assert_same_rows(read_results(out), rows)


@pytest.fixture(scope="module")
def dask_cluster():
    """``dask scheduler`` + 2 ``dask worker`` processes on loopback, as a user starts them."""
    port = _free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    processes = [subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", str(port),
                                          "--no-dashboard"], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            processes.append(subprocess.Popen(dask + ["worker", address, "--nthreads", "1",
                                                      "--no-dashboard", "--host", "127.0.0.1"],
                                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _wait_for_workers(address, 2)
        yield address
    finally:
        for process in reversed(processes):
            process.send_signal(signal.SIGTERM)
        for process in processes:
            try:
                process.wait(30)
            except subprocess.TimeoutExpired:
                process.kill()


def test_the_same_campaign_on_a_dask_scheduler_and_two_workers(campaign_file, local_results,
                                                              dask_cluster, tmp_path):
    _, rows, _ = local_results
    out = tmp_path / "cluster"
    run = _campaign(campaign_file, "--runs", RUNS, "--batch", 50, "--out", out,
                    "--scheduler", dask_cluster)
    assert run.returncode == 0, run.stdout + run.stderr
    assert dask_cluster in run.stderr
    _assert_same_rows(read_results(out), rows)
    assert "run_batch" in _task_prefixes(dask_cluster)


def test_the_tuner_runs_its_axis_groups_on_the_same_cluster(dask_cluster, tmp_path,
                                                           default_config_path):
    out = tmp_path / "tuned.toml"
    tune = subprocess.run([sys.executable, "-m", "ni_mav", "tune", str(default_config_path),
                           "--budget", "4", "--out", str(out), "--scheduler", dask_cluster],
                          capture_output=True, text=True, timeout=900)
    assert tune.returncode == 0, tune.stdout + tune.stderr
    check = subprocess.run([sys.executable, "-m", "ni_mav", "check", str(out)],
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stdout + check.stderr
    prefixes = _task_prefixes(dask_cluster)
    # (Dask names a task's prefix after its function, leading underscores dropped)
    assert "linear_worker" in prefixes and "group_worker" in prefixes, prefixes


def _task_prefixes(address: str) -> set[str]:
    """Names of every task the scheduler has run (its task prefixes outlive the tasks)."""
    from dask.distributed import Client

    with Client(address, timeout="30s") as client:
        return set(client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.task_prefixes)))


def _compile_once(campaign_file) -> None:
    """Compile the kernels here, once, into numba's cache next to the installed sources, before
    any worker starts: on a fresh install every worker process would otherwise compile them at
    the same time (measured in CI: 170 s for the first campaign, with 2 workers on 2 cores)."""
    spec = load_campaign(campaign_file)
    _fly_one(spec, "ni", 1, False)


def _fly_one(spec, controller_name, seed, keep_fault):
    """The true attitude of one run, with or without its drawn gyro fault."""
    from ni_mav.campaign.runner import PHYSICS_RATE_HZ, _setup, batch_inputs
    from sitl.harness.compiled.engine import fly_batch

    _, config, controller = _setup(spec.text, str(spec.source), controller_name)
    columns = {name: [value] for name, value in draw_run(spec, seed).items()}
    if not keep_fault:
        columns.update(gyro_fault=["none"], gyro_fault_at_s=[math.inf])
    vehicles, scenarios, _, _ = batch_inputs(spec, config.airframe, columns)
    return fly_batch(controller, config.airframe, 1, spec.duration_s, vehicles=vehicles,
                     scenarios=scenarios, seeds=[seed], physics_rate_hz=PHYSICS_RATE_HZ).attitude


def _assert_same_rows(got, expected):
    order_got = np.lexsort((got["run"], got["controller"]))
    order_expected = np.lexsort((expected["run"], expected["controller"]))
    for name in ["run", "seed", "controller", *METRICS]:
        a, b = got[name][order_got], expected[name][order_expected]
        if a.dtype.kind == "f":
            np.testing.assert_array_equal(np.nan_to_num(a, nan=-1.0), np.nan_to_num(b, nan=-1.0))
        else:
            assert a.tolist() == b.tolist(), name


def _free_tcp_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _wait_for_workers(address: str, count: int, timeout: float = 120.0) -> None:
    from dask.distributed import Client

    with Client(address, timeout="60s") as client:
        client.wait_for_workers(count, timeout=timeout)
