"""``ni-mav demo``: the SITL and the service end to end over MAVLink, with a tracking report.

The demo starts the project's SITL quadrotor (a subprocess speaking MAVLink like PX4 over loopback
UDP), runs the service in this process against it with :data:`DEMO_STEPS` as the reference,
hands control back to HOLD at the end, and then measures, per step, on the service's loop CSV:
rise time (10-90%), 2% settling time, overshoot, steady-state error and whether the attitude stayed
within :data:`TRACK_TOLERANCE` of the reference from :data:`TRACK_AFTER` seconds after the step
until the next one.
"""

from __future__ import annotations

import asyncio
import math
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ni_mav.analysis.response import step_metrics
from ni_mav.config import ReferenceConfig, ScriptStep
from ni_mav.control.angles import wrap_pi
from ni_mav.records import read_loop_csv
from ni_mav.service.states import State

D = math.radians
#: The reference, relative to engagement: (time [s], (roll, pitch, yaw) [deg], ramp [s], label).
#: Yaw is relative to the yaw at engagement; the SITL starts at yaw 0, so the steps at 13.5 s and
#: 15.5 s cross +-180 deg (170 -> 190 = -170 deg, the short way, and back). The slew before them
#: only positions the vehicle near 180 deg, gently (57 deg/s), but it is scored like the rest.
DEMO_STEPS = (
    (1.0, (20.0, 0.0, 0.0), 0.0, "roll +20 deg"),
    (3.0, (0.0, 0.0, 0.0), 0.0, "roll back to 0"),
    (5.0, (0.0, 20.0, 0.0), 0.0, "pitch +20 deg"),
    (7.0, (0.0, 0.0, 0.0), 0.0, "pitch back to 0"),
    (9.0, (0.0, 0.0, 170.0), 3.0, "yaw slew to +170 deg (3 s ramp)"),
    (13.5, (0.0, 0.0, 190.0), 0.0, "yaw +20 deg across +-180"),
    (15.5, (0.0, 0.0, 170.0), 0.0, "yaw -20 deg back across +-180"),
)
#: Hand back to HOLD this long after engagement [s].
DEMO_END = 17.5
TRACK_TOLERANCE = D(1.0)
TRACK_AFTER = 1.0
#: Steady-state error: mean error over the last this-many seconds before the next step [s].
STEADY_WINDOW = 0.5
AXES = ("roll", "pitch", "yaw")
ENGAGE_TIMEOUT_S = 30.0


def demo_script() -> tuple[ScriptStep, ...]:
    """:data:`DEMO_STEPS` as config script steps (SI)."""
    return tuple(ScriptStep(at=at, attitude=tuple(D(a) for a in angles), ramp=ramp)
                 for at, angles, ramp, _label in DEMO_STEPS)


def demo_config(config, out: Path):
    """``config`` with the demo script as reference and the records in ``out``."""
    reference = ReferenceConfig(mode="script", script=demo_script(), relative_yaw=True)
    return config.with_overrides(reference=reference,
                                 log=replace(config.log, directory=out, tlog=True, csv=True))


# ------------------------------------------------------------------------------ analysis
@dataclass(frozen=True)
class StepResult:
    """Tracking of one reference step (angles in rad, times in s after the step)."""

    label: str
    axis: int
    amplitude: float
    ramp: float
    rise_time: float | None
    settling_time: float | None
    overshoot: float
    steady_error: float
    max_error_after: float
    tracked: bool


def analyse_steps(columns: dict, steps=DEMO_STEPS) -> list[StepResult]:
    """Per-step metrics from a loop CSV (:func:`ni_mav.records.read_loop_csv`) of a demo run."""
    state = np.array(columns["state"])
    active = np.flatnonzero(state == "ACTIVE")
    if active.size == 0:
        return []
    t = np.array(columns["t"]) - columns["t"][active[0]]
    attitude = np.column_stack([columns[a] for a in AXES])
    reference = np.column_stack([columns["ref_" + a] for a in AXES])
    results = []
    for index, (at, _angles, ramp, label) in enumerate(steps):
        end = steps[index + 1][0] if index + 1 < len(steps) else DEMO_END
        window = (t >= at - 0.1) & (t < end) & (state == "ACTIVE")
        if np.count_nonzero(window) < 10:
            continue
        results.append(_step_result(label, t[window] - at, attitude[window], reference[window],
                                    ramp, end - at))
    return results


def _step_result(label, t, attitude, reference, ramp, length) -> StepResult:
    before = reference[np.flatnonzero(t < 0)[-1]] if np.any(t < 0) else reference[0]
    final = reference[-1]
    change = wrap_pi(final - before)
    axis = int(np.argmax(np.abs(change)))
    error = wrap_pi(attitude[:, axis] - reference[:, axis])
    after = t >= 0
    theta = wrap_pi(attitude[after, axis] - before[axis])
    metrics = step_metrics(t[after], theta, np.zeros(np.count_nonzero(after)), change[axis])
    tail = t >= length - STEADY_WINDOW
    check = t >= ramp + TRACK_AFTER
    max_error = float(np.max(np.abs(error[check]))) if np.any(check) else math.inf
    return StepResult(label=label, axis=axis, amplitude=float(change[axis]), ramp=ramp,
                      rise_time=None if ramp else metrics.rise_time,
                      settling_time=None if ramp else metrics.settling_time,
                      overshoot=0.0 if ramp else metrics.overshoot,
                      steady_error=float(np.mean(error[tail])), max_error_after=max_error,
                      tracked=max_error <= TRACK_TOLERANCE)


def format_table(results: list[StepResult]) -> str:
    """The per-step tracking table (degrees, seconds, percent)."""
    def seconds(value):
        return "   -  " if value is None else f"{value:6.3f}"

    header = (f"{'step':34s} {'size':>7s} {'rise':>6s} {'settle':>6s} {'overshoot':>9s} "
              f"{'ss err':>7s} {'max err':>8s}  within 1 deg after {TRACK_AFTER:g} s")
    lines = [header, "-" * len(header)]
    for r in results:
        lines.append(f"{r.label:34s} {math.degrees(r.amplitude):+6.1f}° {seconds(r.rise_time)} "
                     f"{seconds(r.settling_time)} {100 * r.overshoot:8.1f}% "
                     f"{math.degrees(r.steady_error):+6.2f}° {math.degrees(r.max_error_after):7.2f}°  "
                     f"{'yes' if r.tracked else 'NO'}")
    lines.append("(sizes, errors [deg]; rise 10-90% and 2% settling [s]; rise/settle/overshoot "
                 "not given for ramps)")
    return "\n".join(lines)


def plot_demo(columns: dict, path: Path) -> Path:
    """PNG: reference vs attitude per axis [deg], and the NI torque [N m], against time."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    state = np.array(columns["state"])
    active = np.flatnonzero(state == "ACTIVE")
    t0 = columns["t"][active[0]] if active.size else 0.0
    t = np.array(columns["t"]) - t0
    figure, axes = plt.subplots(4, 1, sharex=True, figsize=(10, 10))
    for i, name in enumerate(AXES):
        measured, reference = np.array(columns[name]), np.array(columns["ref_" + name])
        if name == "yaw":  # unwrapped, so that crossing +-180 deg shows as the 20 deg it is
            measured, reference = _unwrap(measured), _unwrap(reference)
        axes[i].plot(t, np.degrees(measured), label=f"{name} (ATTITUDE)")
        axes[i].plot(t, np.degrees(reference), "--", label="reference")
        axes[i].set_ylabel(f"{name} [deg]" + (" (unwrapped)" if name == "yaw" else ""))
        axes[i].legend(loc="best")
        axes[i].grid(True)
    for name in ("torque_x", "torque_y", "torque_z"):
        axes[3].plot(t, columns[name], label=name)
    axes[3].set_ylabel("torque [N m]")
    axes[3].set_xlabel("time since engagement [s]")
    axes[3].legend(loc="upper right")
    axes[3].grid(True)
    figure.suptitle("ni-mav demo: velocity-free NI attitude control over MAVLink (SITL)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def _unwrap(angles: np.ndarray) -> np.ndarray:
    """np.unwrap over the finite samples (NaN where the reference is undefined)."""
    out = angles.copy()
    finite = np.isfinite(angles)
    out[finite] = np.unwrap(angles[finite])
    return out


# ------------------------------------------------------------------------------ running
async def _fly(service, progress):
    """Run the service; stop it :data:`DEMO_END` s after engagement (or if it never engages)."""
    task = asyncio.create_task(service.run())
    loop = asyncio.get_running_loop()
    started = loop.time()
    announced = 0
    while not task.done():
        await asyncio.sleep(0.05)
        engaged_at = service.timers.engaged_at
        if engaged_at is None:
            if loop.time() - started > ENGAGE_TIMEOUT_S:
                service.request_stop(f"not engaged within {ENGAGE_TIMEOUT_S:g} s")
            continue
        elapsed = service.clock() - engaged_at
        while announced < len(DEMO_STEPS) and elapsed >= DEMO_STEPS[announced][0]:
            progress(f"  t = {DEMO_STEPS[announced][0]:4.1f} s: {DEMO_STEPS[announced][3]}")
            announced += 1
        if elapsed >= DEMO_END or (service.state is State.FAILSAFE):
            service.request_stop("demo complete" if elapsed >= DEMO_END else "failsafe during the demo")
    return await task


def run_demo(config, out: Path, plant: str | None = None, duration: float | None = None,
             progress=print) -> int:
    """Fly the demo; returns the exit code (0 when every step tracked).

    Parameters
    ----------
    config : ni_mav.config.Config
        Service config (the reference is replaced by the demo script).
    out : Path
        Output directory (PNG, tlog, CSV, SITL truth log).
    plant : str, optional
        SITL plant (``builtin`` or ``jsbsim``).
    duration : float, optional
        Upper bound on the whole run [s] (a safety net; the demo stops by itself).
    progress : callable
        Where progress lines go.
    """
    from ni_mav.commands.run import install_signal_handlers, print_transition
    from ni_mav.service.service import NiMavService
    from sitl.testing import running_sitl

    out.mkdir(parents=True, exist_ok=True)
    config = demo_config(config, out)
    truth = out / "sitl-truth.npz"
    progress(f"starting the SITL ({plant or 'default'} plant; PX4 v1.13 defaults with "
             "COM_RCL_EXCEPT = 4, the set-up docs/deploy.md asks for without RC) ...")
    with running_sitl(plant=plant, truth_log=truth) as vehicle:
        progress(f"SITL ready; service connecting on {vehicle.companion_url}")
        service = NiMavService(config, connect=vehicle.companion_url, duration=duration,
                               on_transition=print_transition)

        async def main():
            install_signal_handlers(service)
            return await _fly(service, progress)

        report = asyncio.run(main())
    for line in report.lines():
        progress(line)
    csv_path = next((p for p in report.records if p.suffix == ".csv"), None)
    if csv_path is None:
        progress("no loop CSV was written")
        return 1
    _stable_names(report.records, out)
    columns = read_loop_csv(out / "ni-mav-demo.csv")
    results = analyse_steps(columns)
    if not results:
        progress("the service never flew (no ACTIVE period): see the transitions above")
        return 1
    progress("")
    progress(format_table(results))
    png = plot_demo(columns, out / "ni-mav-demo.png")
    progress(f"\nplot: {png}\nrecords: {out / 'ni-mav-demo.tlog'}, {out / 'ni-mav-demo.csv'}, {truth}")
    tracked = all(r.tracked for r in results) and len(results) == len(DEMO_STEPS)
    progress("every step tracked" if tracked else "NOT every step tracked")
    return 0 if tracked else 1


def _stable_names(paths, out: Path) -> None:
    """Rename the service's timestamped records to ``ni-mav-demo.{tlog,csv}``."""
    for path in paths:
        target = out / f"ni-mav-demo{path.suffix}"
        if path != target:
            shutil.move(str(path), target)


def main_progress(line: str) -> None:
    """Progress printer (flushed, so that a pipe or journald sees each line at once)."""
    print(line, flush=True)
