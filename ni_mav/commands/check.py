"""``ni-mav check CONFIG``: the stability certificate of a config's gains."""

from __future__ import annotations

import argparse
import json
import math

from ni_mav.analysis.certificate import (
    GAMMA_DESIGN_LIMIT, AxisCertificate, CertificateReport, LoopAnalysis, certify,
)
from ni_mav.analysis.response import StepMetrics
from ni_mav.analysis.sni import SNICheck
from ni_mav.config import load_config
from ni_mav.errors import ConfigError

HELP = f"""\
Certify the NI gains of a config before anything flies.

The law (paper Sections 4.1-4.2) is tau = -Kp e + v with the outer filter v' = -Gamma Phi v + Gamma e.
The gains are CERTIFIED when all of these hold:

  1. DC-gain condition (paper Assumption 4): phi_i kp_i > 1 on every axis, i.e.
     gamma^2 = max_i 1/(phi_i kp_i)^2 < 1. The margin 1 - gamma is shown; gamma above the
     project's design limit {GAMMA_DESIGN_LIMIT} is a warning, not a failure.
  2. Kp and Gamma are positive definite (eigenvalues shown).
  3. The outer filter C(s) = (sI + Gamma Phi)^-1 Gamma is strictly negative imaginary:
     j[C(jw) - C(jw)^*] > 0 for w in (0, inf), checked on a log grid; and the sampled filter the
     controller runs (zoh or tustin, at the loop rate) satisfies j[C(e^jw) - C(e^jw)^*] > 0 on (0, pi).
  4. The sampled linearised closed loop is stable (every |z| < 1): plant 1/(J s^2) behind the
     airframe's motor lag, zero-order hold at the loop rate, the controller's own discrete
     filter, one sample of computation delay.

Also shown, per axis: the continuous poles of J s^3 + J Gamma phi s^2 + kp s + Gamma (kp phi - 1)
(a coupled 3-axis loop when Gamma is a full matrix), the sampled poles, the damping of the
dominant pair, the static stiffness kp - 1/phi (a disturbance torque d leaves d/(kp - 1/phi) of
error), and the predicted 20 deg step (rise 10-90%, 2% settling, overshoot): linear, with the
torque clipped at the configured limit, and (informative only) with 10 ms of extra sensor latency.
The linear line is what small steps do (scaled): linearised, the law is the lead
-kp (s + z)/(s + Gamma phi) e whose zero z = Gamma phi (1 - 1/(phi kp)) is slow, so small
reference steps overshoot a lot (about 50% for the defaults). Filtering the reference through
z/(s + z) cancels that zero (defaults: 0.5% overshoot, 0.49 s); a linear ramp only reduces it.
Large steps are shaped by the torque clip instead.

Robustness (informative: the service refuses only a nominally unstable loop), per loop on the
same sampled model: the gain margins (factors on the torque the vehicle really produces per unit
commanded), the phase margin at crossover, the delay margin (extra latency at which the loop
goes unstable), and the spectral radius over a box of inertia x0.5..x2, motor lag x1..x2, extra
latency 0..40 ms and torque scale x0.7..x1.4 (3 points per range, corners included).

With [controller] ki > 0 (integral action, beyond the paper) conditions 1-3 are the NI part's and
condition 4 includes the integrator.

Rates mode ([output] mode = "rates", or --output-mode rates): the service sends body rates
(NI torque / mixer scale / the rate loop's P) and the autopilot's rate PID closes its own loop
on its gyro. Condition 4, the step predictions and the robustness are then computed on *that*
loop: the NI law through the autopilot's linearised rate loop (PX4: K, P, I, D on the
IMU_DGYRO_CUTOFF-filtered acceleration, FF, IMU_GYRO_CUTOFF, at IMU_GYRO_RATEMAX; ArduCopter:
input_rate_bf_roll_pitch_yaw's attitude target and ATC_ANG_*_P, ATC_RAT_* P, I, D, FF and its
FLTT/FLTE/FLTD filters, INS_GYRO_FILTER, at SCHED_LOOP_RATE), the mixer, the motors. Its gains
are the autopilot's defaults (as the project's SITL emulates them: 250 Hz) for --autopilot
(default: the config's [link] autopilot, PX4 for "auto"), or those of a parameter file saved
from the vehicle (--autopilot-params: QGroundControl .params or ArduPilot .parm; what the file
lacks takes the autopilot's default, and the report says which). With [output] mode = "auto"
the torque loop is certified and a summary of the rates loop on both autopilots' defaults
follows (the service picks rates on PX4 v1.14+ and ArduPilot).

exit status: 0 certified, 1 a condition fails (the message names axis, values and condition),
2 config error.
"""


def add_rate_loop_arguments(parser, params_note: str = "") -> None:
    """``--autopilot`` and ``--autopilot-params``: the rate loop a ``rates``-mode command models
    (``ni-mav check``, ``ni-mav tune``)."""
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"),
                        help="rates mode: that autopilot's default rate loop (default: the "
                             "config's [link] autopilot, PX4 for auto)")
    parser.add_argument("--autopilot-params", metavar="FILE",
                        help="rates mode: the rate loop of a parameter file saved from the "
                             "vehicle (QGC .params or ArduPilot .parm)" + params_note)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("check", help="certify a config's gains (exit 0 = certified)",
                                   description=HELP,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", help="service config TOML, e.g. configs/ni-f450.toml")
    parser.add_argument("--json", action="store_true",
                        help="print the full report as JSON (complex poles as [re, im] pairs)")
    parser.add_argument("--output-mode", choices=("actuator", "rates"),
                        help="certify this loop instead of the config's [output] mode")
    add_rate_loop_arguments(parser, "; implies --output-mode rates")
    parser.set_defaults(handler=run)


def run(args) -> int:
    from ni_mav.analysis.robustness import UncertaintyBox, robustness

    config = load_config(args.config, certify=False)
    rate_loop = _rate_loop_of(args, config)
    report = certify(config, rate_loop)
    margins = robustness(config, rate_loop=rate_loop)
    summary = (_rates_summary(config) if rate_loop is None and config.output.mode == "auto"
               and args.output_mode is None else [])
    if args.json:
        print(json.dumps({**report.to_dict(), "robustness": [m.to_dict() for m in margins],
                          "rates_summary": summary}, indent=2))
    else:
        print(render(report, margins, UncertaintyBox(), summary))
    return 0 if report.certified else 1


def _rate_loop_of(args, config):
    """The rate loop the check goes through (None: the torque loop), from the options."""
    from ni_mav.analysis.rate_loop import default_rate_loop
    from ni_mav.analysis.rate_loop_params import rate_loop_from_params, read_param_file

    if args.autopilot_params:
        if args.output_mode == "actuator":
            raise ConfigError(args.autopilot_params, "--output-mode", "actuator",
                              "rates (a parameter file describes the rates loop)")
        flavour, params = read_param_file(args.autopilot_params)
        if args.autopilot and args.autopilot != flavour:
            raise ConfigError(args.autopilot_params, "--autopilot", args.autopilot,
                              f"{flavour} (the file holds {flavour} parameters)")
        return rate_loop_from_params(flavour, params, source="file")
    rates = args.output_mode == "rates" or (args.output_mode is None and (
        config.output.mode == "rates" or args.autopilot is not None))
    if not rates:
        return None
    flavour = args.autopilot or ("ardupilot" if config.link.autopilot == "ardupilot" else "px4")
    return default_rate_loop(flavour)


def _rates_summary(config) -> list[dict]:
    """The rates loop's sampled radius on both autopilots' defaults (``[output] mode = "auto"``)."""
    from ni_mav.analysis.certificate import sampled_radii
    from ni_mav.analysis.rate_loop import default_rate_loop

    rows = []
    for flavour in ("px4", "ardupilot"):
        radii = sampled_radii(config, default_rate_loop(flavour))
        worst = max(radii, key=radii.get)
        rows.append({"autopilot": flavour, "certified": bool(radii[worst] < 1.0),
                     "max_radius": radii[worst], "worst_loop": worst})
    return rows


# ----------------------------------------------------------------------------------- rendering
def render(report: CertificateReport, margins=(), box=None, rates_summary=()) -> str:
    """The human-readable certificate (and the robustness block, when ``margins`` are given)."""
    lines = [f"ni-mav check: {report.source}",
             f"  model: {report.rate_hz:g} Hz loop, {report.discretisation} filter, "
             f"{report.delay_samples} sample computation delay, motor lag "
             f"{report.motor_time_constant:g} s, J = {report.inertia} kg m^2"]
    lines += _loop_model_lines(report) + [""]
    lines += _conditions(report)
    loops = {loop.name: loop for loop in report.loops}
    for axis in report.axes:
        lines += [""] + _axis_block(axis, loops.get(axis.loop), report)
    for loop in report.loops:
        if "+" in loop.name:
            lines += [""] + _loop_lines(loop, report, f"coupled loop {loop.name} (full Gamma)")
    if margins:
        lines += [""] + _robustness_lines(margins, box)
    if rates_summary:
        lines += ["", "rates mode (the service picks it on PX4 v1.14+ and ArduPilot; informative "
                      "here, certify it with --output-mode rates --autopilot px4|ardupilot):"]
        lines += [f"  {_mark(row['certified'])} {row['autopilot']} default rate loop: max |z| = "
                  f"{_num(row['max_radius'], 5)} ({row['worst_loop']})" for row in rates_summary]
    lines.append("")
    lines += [f"  WARN {warning}" for warning in report.warnings]
    lines += [f"  FAIL {failure}" for failure in report.failures]
    verdict = "CERTIFIED" if report.certified else "NOT CERTIFIED"
    lines.append(f"verdict: {verdict} (gamma = {_num(report.gamma, 5)})")
    return "\n".join(lines)


def _loop_model_lines(report: CertificateReport) -> list[str]:
    """Which loop the certificate closes: the torque loop, or the rates loop and its source."""
    if report.rate_loop is None:
        return ["  loop: torque (actuator mode): the NI torque drives the airframe directly"]
    loop = report.rate_loop
    modelled = report.rate_loop_ticks * report.rate_hz
    lines = [f"  loop: rates: the NI law through the {loop['description']}",
             f"    modelled at {modelled:g} Hz ({report.rate_loop_ticks} autopilot tick(s) per "
             f"loop period" + ("" if math.isclose(modelled, loop["rate_hz"]) else
                               f"; the vehicle's {loop['rate_hz']:g} Hz rounded") + ")"]
    sources = loop.get("sources") or {}
    defaulted = sorted(name for name, where in sources.items() if where == "default")
    if sources:
        lines.append(f"    {len(sources) - len(defaulted)} of {len(sources)} parameters from the "
                     f"{next((w for w in sources.values() if w != 'default'), 'file')}"
                     + (f"; defaults for {', '.join(defaulted)}" if defaulted else ""))
    else:
        lines.append(f"    the {loop['flavour']} defaults the project's SITL emulates")
    return lines


def _robustness_lines(margins, box) -> list[str]:
    import math

    lines = ["robustness (informative; the service refuses only a nominally unstable loop):"]
    span = (f"inertia x{box.inertia_scale[0]:g}..{box.inertia_scale[1]:g}, motor lag "
            f"x{box.motor_lag_scale[0]:g}..{box.motor_lag_scale[1]:g}, latency "
            f"+{1000 * box.extra_latency_s[0]:g}..{1000 * box.extra_latency_s[1]:g} ms, torque "
            f"x{box.torque_scale[0]:g}..{box.torque_scale[1]:g}")
    for m in margins:
        if m.box_points == 0:
            lines.append(f"  {m.loop}: nominally unstable, no margins")
            continue
        up = "> 100x" if m.gain_margin_up is None else \
            f"x{m.gain_margin_up:.2f} ({20 * math.log10(m.gain_margin_up):+.1f} dB)"
        down = "< 1/100" if m.gain_margin_down is None else f"x{m.gain_margin_down:.2f}"
        phase = "-" if m.phase_margin_deg is None else \
            f"{m.phase_margin_deg:.1f} deg at {m.crossover_rad_s:.1f} rad/s"
        delay = "> 200 ms" if m.delay_margin_s is None else f"{1000 * m.delay_margin_s:.1f} ms"
        worst = m.box_worst_point
        lines.append(f"  {m.loop}: gain margin up {up}, down {down}; phase margin {phase}; "
                     f"delay margin {delay}")
        lines.append(f"    box ({span}): {m.box_stable}/{m.box_points} points stable; worst max "
                     f"|z| = {m.box_worst_radius:.4f} at inertia x{worst['inertia_scale']:g}, lag "
                     f"x{worst['motor_lag_scale']:g}, +{1000 * worst['extra_latency_s']:g} ms, "
                     f"torque x{worst['torque_scale']:g}")
    return lines


def _mark(ok: bool) -> str:
    return "[pass]" if ok else "[FAIL]"


def _num(value, digits: int = 4) -> str:
    if value is None:
        return "-"
    return f"{value:.{digits}g}"


def _conditions(report: CertificateReport) -> list[str]:
    limit = "within" if report.within_design_limit else "ABOVE"
    lines = [
        f"  {_mark(report.dc_condition)} DC-gain condition (Assumption 4): gamma = max 1/(phi_i kp_i) = "
        f"{_num(report.gamma, 5)} {'<' if report.dc_condition else '>='} 1, "
        f"margin 1 - gamma = {_num(report.margin, 4)} "
        f"({limit} the design limit gamma <= {report.gamma_design_limit})",
        f"  {_mark(report.kp_positive_definite)} Kp > 0: eigenvalues "
        f"[{', '.join(_num(v, 5) for v in report.kp_eigenvalues)}]",
        f"  {_mark(report.gamma_positive_definite)} Gamma = Gamma^T > 0: eigenvalues "
        f"[{', '.join(_num(v, 5) for v in report.gamma_eigenvalues)}]",
    ]
    for check, label in ((report.sni_continuous, "SNI, continuous C(s)"),
                         (report.sni_discrete, f"SNI, sampled C(z) ({report.discretisation})")):
        lines.append(_sni_line(check, label))
    radius = max((loop.sampled_radius for loop in report.loops), default=None)
    with_integral = any(k > 0 for k in report.ki)
    lines.append(f"  {_mark(report.sampled_stable)} sampled closed loop stable: max |z| = "
                 f"{_num(radius, 5)} {'<' if report.sampled_stable else '>='} 1"
                 + (" (with the integral term)" if with_integral else ""))
    if with_integral:
        lines.append(f"    integral action ki = [{', '.join(_num(k, 4) for k in report.ki)}] "
                     f"N m/(rad s): beyond the paper, whose conditions above are the NI part's; "
                     f"the sampled loop with the integrator is what certifies it")
    return lines


def _sni_line(check: SNICheck | None, label: str) -> str:
    if check is None:
        return f"  [FAIL] {label}: not analysed"
    unit = "rad/s" if check.domain == "continuous" else "rad/sample"
    return (f"  {_mark(check.passed)} {label}: min eig j[C - C^*] = {check.min_eigenvalue:.3g} "
            f"(at w = {check.at_frequency:.3g} {unit}) over w in [{check.grid_low:.3g}, "
            f"{check.grid_high:.3g}] {unit}, {check.points} points")


def _axis_block(axis: AxisCertificate, loop: LoopAnalysis | None, report) -> list[str]:
    lead = f", lead ratio {axis.lead_ratio:.3g}" if axis.lead_ratio else ""
    lines = [f"{axis.axis}: kp = {axis.kp:g} N m/rad, Gamma = {axis.gamma:g}, phi = {axis.phi:g} "
             f"rad/(N m)",
             f"  {_mark(axis.dc_condition)} phi*kp = {axis.phi_kp:.5g} "
             f"{'>' if axis.dc_condition else '<='} 1, margin "
             f"{axis.margin:.4f}, stiffness kp - 1/phi = {axis.dc_stiffness:.3g} N m/rad{lead}"]
    if loop is not None and "+" not in loop.name:
        lines += _loop_lines(loop, report, None)
    lines += _step_table(axis, report)
    return lines


def _loop_lines(loop: LoopAnalysis, report, title: str | None) -> list[str]:
    lines = [title] if title else []
    lines.append(f"  poles, continuous [1/s]: {_poles(loop.continuous_poles)}"
                 f"   (damping {_num(loop.continuous_damping, 3)})")
    lines.append(f"  poles, sampled |z|: {', '.join(f'{abs(z):.4f}' for z in loop.sampled_poles)}")
    lines.append(f"    as s = ln(z)/T [1/s]: {_poles(loop.sampled_s_poles)}")
    lines.append(f"  {_mark(loop.sampled_stable)} sampled: max |z| = {loop.sampled_radius:.5f}, "
                 f"dominant damping {_num(loop.sampled_damping, 3)} at "
                 f"{_num(loop.sampled_natural_frequency, 3)} rad/s; with "
                 f"{report.informative_latency_s * 1000:g} ms more latency: max |z| = "
                 f"{loop.latency_radius:.5f}, damping {_num(loop.latency_damping, 3)}")
    return lines


def _poles(poles) -> str:
    """Poles with conjugate pairs written once as ``a +- bj``."""
    parts, skip = [], set()
    for i, pole in enumerate(poles):
        if i in skip:
            continue
        if abs(pole.imag) > 1e-9 * max(1.0, abs(pole)):
            partner = next((j for j in range(i + 1, len(poles))
                            if j not in skip and abs(poles[j] - pole.conjugate()) < 1e-6 * abs(pole)),
                           None)
            if partner is not None:
                skip.add(partner)
                parts.append(f"{pole.real:.4g} +- {abs(pole.imag):.4g}j")
                continue
            parts.append(f"{pole.real:.4g}{pole.imag:+.4g}j")
        else:
            parts.append(f"{pole.real:.4g}")
    return ", ".join(parts)


def _step_table(axis: AxisCertificate, report) -> list[str]:
    lines = [f"  predicted {report.step_deg:g} deg step   rise 10-90%   2% settling   overshoot"
             "   peak torque"]
    limit = "" if axis.torque_limit is None else f" at {axis.torque_limit:.3g} N m"
    latency = f"+{report.informative_latency_s * 1000:g} ms latency"
    for label, step in (("linear", axis.step_linear), (f"clipped{limit}", axis.step_clipped),
                        (latency + (" (clipped)" if axis.torque_limit else ""), axis.step_latency)):
        lines.append(f"    {label:<27s}{_step_cells(step)}")
    return lines


def _step_cells(step: StepMetrics | None) -> str:
    if step is None:
        return "not predicted (unstable loop or no torque limit)"
    rise = "-" if step.rise_time is None else f"{step.rise_time:.3f} s"
    settle = (f"{step.settling_time:.3f} s" if step.settled
              else f"> {step.horizon:.1f} s")
    return (f"{rise:>10s}   {settle:>11s}   {100 * step.overshoot:8.1f}%   "
            f"{step.peak_torque:8.3g} N m")
