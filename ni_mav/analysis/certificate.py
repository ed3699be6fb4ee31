"""The stability certificate of an NI gain set (paper Section 4.2, Assumption 4 and the final theorem).

A gain set is **certified** when all of these hold:

1. the DC-gain condition ``phi_i kp_i > 1`` on every axis, i.e. the paper's
   ``gamma^2 = max_i 1/(phi_i kp_i)^2 < 1`` (Assumption 4);
2. ``Kp`` and ``Gamma`` are positive definite (their eigenvalues are listed);
3. the outer filter ``C(s) = (sI + Gamma Phi)^-1 Gamma`` (eq. ``SNI_controller``) is strictly
   negative imaginary, checked numerically in continuous time and, for the sampled filter the
   controller runs, on the unit circle (:mod:`ni_mav.analysis.sni`);
4. the sampled linearised closed loop (plant ``1/(J s^2)``, the airframe's motor lag, ZOH at the
   loop rate, the controller's own discrete filter, one sample of computation delay) is stable:
   every ``|z| < 1`` (:mod:`ni_mav.analysis.linear`).

The report also carries what an engineer needs to judge the gains: the margin ``1 - gamma`` and
whether ``gamma <= GAMMA_DESIGN_LIMIT`` (a warning, not a failure), the continuous poles of
``J s^3 + J Gamma phi s^2 + kp s + Gamma (kp phi - 1)``, the sampled poles, damping, and the
predicted response to a 20 deg step (linear and with the torque clipped), plus an informative
variant with the default 10 ms sensor latency.

In ``rates`` mode the loop of condition 4 (and of the margins and the step predictions) is the
one the vehicle really closes: the NI law's torque converted to body rates, through the
autopilot's linearised rate loop, its mixer normalisation and the motors
(:mod:`ni_mav.analysis.rate_loop`). Conditions 1-3 are the law's own and do not change.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ni_mav.analysis.linear import (
    characteristic_polynomial, continuous_closed_loop, dominant_damping, equivalent_s_poles,
)
from ni_mav.analysis.rate_loop import (RateLoop, default_rate_loop, flown_effectiveness,
                                       loop_builder, substeps)
from ni_mav.analysis.response import StepMetrics, step_response
from ni_mav.analysis.sni import SNICheck, continuous_sni, discrete_sni
from ni_mav.control.ni import discretise_filter

#: The design margin every shipped config must meet: gamma = max 1/(phi kp) <= this.
GAMMA_DESIGN_LIMIT = 0.95
AXES = ("roll", "pitch", "yaw")
#: Size of the predicted reference step [deg].
STEP_DEG = 20.0
#: The informative extra latency [s]: a typical estimator/ATTITUDE latency.
SENSOR_LATENCY_S = 0.010


@dataclass
class LoopAnalysis:
    """Poles of one closed loop: one axis, or the coupled 3-axis loop when Gamma is not diagonal.

    Attributes
    ----------
    name : str
        ``roll``, ``pitch``, ``yaw`` or ``roll+pitch+yaw``.
    continuous_poles : list of complex
        Continuous linearised loop (no motor lag, no delay) [1/s].
    continuous_stable : bool
        All continuous poles in the open left half-plane.
    continuous_damping : float or None
        Damping ratio of the dominant complex continuous pair (None: all real).
    sampled_poles : list of complex
        Discrete poles z of the sampled loop (motor lag, ZOH, delay), largest ``|z|`` first.
    sampled_s_poles : list of complex
        Their equivalents ``ln(z)/T`` [1/s].
    sampled_radius : float
        Largest ``|z|``.
    sampled_stable : bool
        ``sampled_radius < 1``.
    sampled_damping, sampled_natural_frequency : float or None
        Damping ratio and natural frequency [rad/s] of the dominant sampled pair.
    latency_radius : float
        Largest ``|z|`` with the extra informative latency.
    latency_stable : bool
    latency_damping : float or None
    """

    name: str
    continuous_poles: list
    continuous_stable: bool
    continuous_damping: float | None
    sampled_poles: list
    sampled_s_poles: list
    sampled_radius: float
    sampled_stable: bool
    sampled_damping: float | None
    sampled_natural_frequency: float | None
    latency_radius: float
    latency_stable: bool
    latency_damping: float | None


@dataclass
class AxisCertificate:
    """Gains, DC-gain condition and predicted step responses of one axis.

    Attributes
    ----------
    axis : str
    kp : float
        [N m/rad].
    gamma : float
        Gamma's diagonal entry for this axis.
    phi : float
        [rad/(N m)].
    phi_kp : float
        ``phi kp``; the DC-gain condition needs it > 1.
    margin : float
        ``1 - 1/(phi kp)`` (this axis's share of ``1 - gamma``).
    dc_condition : bool
    dc_stiffness : float
        Static stiffness ``kp - 1/phi`` [N m/rad]: a constant disturbance torque d leaves an
        error ``d / (kp - 1/phi)``.
    lead_ratio : float or None
        Pole/zero ratio of the equivalent lead ``phi kp / (phi kp - 1)`` (None if undefined).
    torque_limit : float or None
        Torque clip [N m] used for the clipped responses.
    loop : str
        Name of the :class:`LoopAnalysis` this axis belongs to.
    step_linear : StepMetrics or None
        Linear sampled loop, 20 deg step (what small steps look like, scaled).
    step_clipped : StepMetrics or None
        Same loop with the torque clipped, 20 deg step (what a 20 deg step really does).
    step_latency : StepMetrics or None
        The clipped (or, with no limit, linear) response with the informative extra latency.
    """

    axis: str
    kp: float
    gamma: float
    phi: float
    phi_kp: float
    margin: float
    dc_condition: bool
    dc_stiffness: float
    lead_ratio: float | None
    torque_limit: float | None
    loop: str = ""
    step_linear: StepMetrics | None = None
    step_clipped: StepMetrics | None = None
    step_latency: StepMetrics | None = None


@dataclass
class CertificateReport:
    """Outcome of :func:`certify` / :func:`certify_gains`.

    ``certified``, ``gamma`` and ``failures`` are the contract :mod:`ni_mav.config` relies on;
    the rest is detail for ``ni-mav check``. ``warnings`` never affect ``certified``.
    """

    gamma: float
    certified: bool
    failures: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    margin: float = 0.0
    gamma_design_limit: float = GAMMA_DESIGN_LIMIT
    within_design_limit: bool = False
    dc_condition: bool = False
    kp_eigenvalues: list = field(default_factory=list)
    gamma_eigenvalues: list = field(default_factory=list)
    kp_positive_definite: bool = False
    gamma_positive_definite: bool = False
    sni_continuous: SNICheck | None = None
    sni_discrete: SNICheck | None = None
    sampled_stable: bool = False
    rate_hz: float = 0.0
    discretisation: str = "zoh"
    delay_samples: int = 1
    extra_latency_s: float = 0.0
    informative_latency_s: float = SENSOR_LATENCY_S
    motor_time_constant: float = 0.0
    inertia: list = field(default_factory=list)
    #: Integral gain per axis [N m/(rad s)] (beyond the paper; zeros: the paper's law).
    ki: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    step_deg: float = STEP_DEG
    #: "actuator": the torque loop; "rates": the NI law through the autopilot's rate loop.
    output_mode: str = "actuator"
    #: The autopilot's rate loop of a "rates" certificate (:class:`RateLoop` as a dict).
    rate_loop: dict | None = None
    #: Autopilot ticks per loop period in the rates model (its rate, as modelled, is this x rate_hz).
    rate_loop_ticks: int = 0
    #: Whether the step responses were predicted (the service's configure-time check skips them).
    predict_steps: bool = True
    axes: list[AxisCertificate] = field(default_factory=list)
    loops: list[LoopAnalysis] = field(default_factory=list)
    source: str = ""

    def to_dict(self) -> dict:
        """A JSON-ready dict: floats, complex numbers as ``[re, im]``, non-finite numbers as None."""
        return _jsonable(asdict(self))


def _jsonable(value):
    if isinstance(value, dict):
        return {key: _jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(item) for item in value]
    if isinstance(value, (complex, np.complexfloating)):
        return [_jsonable(float(value.real)), _jsonable(float(value.imag))]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


# ---------------------------------------------------------------------------------- entry points
def certify(config, rate_loop: RateLoop | None = None, service_rate_p=None,
            effectiveness=None, predict_steps: bool = True) -> CertificateReport:
    """Certify the gains of a :class:`ni_mav.config.Config` against its airframe and loop rate.

    The loop certified is the one its ``[output] mode`` closes (:func:`certified_rate_loop`):
    the torque loop, or in ``rates`` mode the law through ``rate_loop`` (default: the defaults of
    the config's ``[link] autopilot``, PX4's when that is "auto"). ``service_rate_p`` is the
    rate-loop P the service divides by (default: the rate loop's own P). ``effectiveness`` is
    the torque per unit of the autopilot's normalised torque [N m] (default: the airframe file's
    frame in that autopilot's mixer units, :meth:`ni_mav.airframe.Airframe.for_autopilot`; the
    service passes the table the vehicle reported). ``predict_steps=False`` skips the step
    predictions (informative; the verdict does not depend on them).
    """
    controller, airframe = config.controller, config.airframe
    rate_loop = certified_rate_loop(config, rate_loop)
    if rate_loop is not None and effectiveness is None:
        effectiveness = flown_effectiveness(airframe, rate_loop)
    return certify_gains(controller.kp, controller.gamma_matrix, controller.phi, config.loop.rate_hz,
                         airframe.inertia, airframe.motor_time_constant,
                         discretisation=controller.discretisation,
                         torque_limit=controller.torque_limit, source=str(config.source),
                         ki=controller.ki, rate_loop=rate_loop, effectiveness=effectiveness,
                         service_rate_p=service_rate_p, predict_steps=predict_steps)


def sampled_radii(config, rate_loop: RateLoop | None = None) -> dict[str, float]:
    """Largest ``|z|`` of each nominal sampled loop (condition 4 alone, no step predictions): the
    quick look ``ni-mav check`` takes at the rates loop of ``[output] mode = "auto"``."""
    controller, airframe = config.controller, config.airframe
    rate_loop = certified_rate_loop(config, rate_loop)
    effectiveness = None if rate_loop is None else flown_effectiveness(airframe, rate_loop)
    build = loop_builder(rate_loop, effectiveness, config.loop.rate_hz)
    gamma_m = controller.gamma_matrix
    diagonal = np.allclose(gamma_m, np.diag(np.diag(gamma_m)), rtol=0, atol=0)
    radii = {}
    for group in ([[i] for i in range(3)] if diagonal else [[0, 1, 2]]):
        sub = gamma_m[np.ix_(group, group)]
        loop = build(group, np.asarray(controller.kp)[group], sub if len(group) > 1 else np.diag(sub),
                     np.asarray(controller.phi)[group], np.asarray(airframe.inertia)[group],
                     airframe.motor_time_constant, 1, 0.0, controller.discretisation,
                     np.asarray(controller.ki)[group])
        radii["+".join(AXES[i] for i in group)] = loop.spectral_radius()
    return radii


def certified_rate_loop(config, rate_loop: RateLoop | None = None) -> RateLoop | None:
    """The autopilot rate loop a config's certificate goes through (None: the torque loop).

    ``rate_loop`` when given (the vehicle's, or a parameter file's); else, in ``rates`` mode, the
    defaults of the config's autopilot (PX4's for "auto"), and with ``[output] mode = "auto"`` on
    ArduPilot (which has no actuator input, so "auto" flies rates there) ArduCopter's defaults;
    else None (the torque loop: actuator mode, or "auto", which PX4 v1.13 flies in actuator mode;
    the service certifies the vehicle's own rate loop at configure when it flies rates).
    """
    if rate_loop is not None:
        return rate_loop
    ardupilot = config.link.autopilot == "ardupilot"
    if config.output.mode == "rates" or (config.output.mode == "auto" and ardupilot):
        return default_rate_loop("ardupilot" if ardupilot else "px4")
    return None


def certify_gains(kp, gamma, phi, rate_hz: float, inertia, motor_time_constant: float,
                  delay_samples: int = 1, extra_latency_s: float = 0.0, *,
                  discretisation: str = "zoh", torque_limit=None, step_deg: float = STEP_DEG,
                  informative_latency_s: float = SENSOR_LATENCY_S,
                  source: str = "", ki=None, rate_loop: RateLoop | None = None,
                  effectiveness=None, service_rate_p=None,
                  predict_steps: bool = True) -> CertificateReport:
    """Certify raw NI gains (no config file needed; the tuner and the tests use this).

    Parameters
    ----------
    kp : array_like, shape (3,)
        Inner-loop stiffness per axis [N m/rad].
    gamma : array_like, shape (3,) or (3, 3)
        Gamma: diagonal values or a symmetric matrix.
    phi : float or array_like, shape (3,)
        Phi diagonal [rad/(N m)].
    rate_hz : float
        Control loop rate [Hz].
    inertia : array_like, shape (3,)
        Ixx, Iyy, Izz [kg m^2].
    motor_time_constant : float
        First-order motor lag [s] (0 for none).
    delay_samples : int
        Whole samples of computation delay in the certified loop (1: the torque computed from
        sample k acts from sample k+1).
    extra_latency_s : float
        Extra pure delay in the certified loop [s] (any fraction of a sample).
    discretisation : {"zoh", "tustin"}
        The controller's filter discretisation.
    torque_limit : float or array_like, shape (3,), optional
        Torque clip [N m] for the clipped step responses; None skips them.
    step_deg : float
        Predicted reference step [deg].
    informative_latency_s : float
        Latency added on top for the informative variant [s].
    source : str
        Where the gains came from, for messages.
    ki : array_like, shape (3,), optional
        Integral gain [N m/(rad s)] (:mod:`ni_mav.control.integral`). The paper's conditions are
        checked on the NI part as before; the integrator enters the sampled closed loop, which
        must then be stable with it.
    rate_loop : RateLoop, optional
        Certify the ``rates`` loop through this autopilot rate loop instead of the torque loop.
    effectiveness : array_like, shape (3,)
        Body torque per unit normalised torque [N m] (the mixer's diagonal); needed with
        ``rate_loop``.
    service_rate_p : array_like, shape (3,), optional
        The rate-loop P the service's rates encoder divides by (default ``rate_loop``'s ``K P``).
    predict_steps : bool
        Predict the 20 deg steps (informative; False skips them, the verdict is the same).

    Returns
    -------
    CertificateReport
    """
    kp_v = np.asarray(kp, dtype=float).reshape(3)
    phi_v = np.broadcast_to(np.asarray(phi, dtype=float), (3,)).astype(float)
    gamma_m = np.asarray(gamma, dtype=float)
    gamma_m = np.diag(gamma_m) if gamma_m.shape == (3,) else gamma_m.reshape(3, 3)
    inertia_v = np.asarray(inertia, dtype=float).reshape(3)
    limit = None if torque_limit is None else np.broadcast_to(np.asarray(torque_limit, float), (3,))

    report = CertificateReport(
        gamma=math.inf, certified=False, rate_hz=float(rate_hz), discretisation=discretisation,
        delay_samples=int(delay_samples), extra_latency_s=float(extra_latency_s),
        informative_latency_s=float(informative_latency_s),
        motor_time_constant=float(motor_time_constant), inertia=inertia_v.tolist(),
        ki=[0.0, 0.0, 0.0] if ki is None else np.broadcast_to(np.asarray(ki, float), (3,)).tolist(),
        step_deg=float(step_deg), source=source, predict_steps=bool(predict_steps))
    build = loop_builder(rate_loop, effectiveness, rate_hz, service_rate_p)
    if rate_loop is not None:
        report.output_mode, report.rate_loop = "rates", _rate_loop_dict(rate_loop)
        report.rate_loop_ticks = substeps(rate_hz, rate_loop.rate_hz)
    _check_dc_condition(report, kp_v, gamma_m, phi_v, limit)
    _check_definiteness(report, kp_v, gamma_m)
    analysable = report.gamma_positive_definite and np.all(phi_v > 0) and np.all(np.isfinite(phi_v))
    if analysable:
        _check_sni(report, gamma_m, phi_v)
        _analyse_loops(report, build, kp_v, gamma_m, phi_v, limit)
    else:
        report.failures.append("the SNI checks and closed-loop poles need a symmetric positive-"
                               "definite Gamma and phi > 0: not analysed")
    report.certified = bool(report.dc_condition and report.kp_positive_definite
                            and report.gamma_positive_definite and analysable
                            and report.sni_continuous.passed and report.sni_discrete.passed
                            and report.sampled_stable)
    return report


def _rate_loop_dict(rate_loop: RateLoop) -> dict:
    values = asdict(rate_loop)
    values["description"] = rate_loop.describe()
    return values


# ------------------------------------------------------------------------------------ conditions
def _check_dc_condition(report: CertificateReport, kp, gamma_m, phi, limit) -> None:
    """Paper Assumption 4: ``gamma^2 = max_i 1/(phi_i kp_i)^2 < 1``, i.e. ``phi_i kp_i > 1``."""
    products = phi * kp
    report.gamma = float(np.max(1.0 / products)) if np.all(products > 0) else math.inf
    report.margin = 1.0 - report.gamma
    report.dc_condition = bool(np.all(products > 1.0))
    report.within_design_limit = report.gamma <= GAMMA_DESIGN_LIMIT
    for i, axis in enumerate(AXES):
        product = float(products[i])
        report.axes.append(AxisCertificate(
            axis=axis, kp=float(kp[i]), gamma=float(gamma_m[i, i]), phi=float(phi[i]),
            phi_kp=product, margin=(1.0 - 1.0 / product) if product != 0 else -math.inf,
            dc_condition=product > 1.0,
            dc_stiffness=float(kp[i] - 1.0 / phi[i]) if phi[i] != 0 else -math.inf,
            lead_ratio=product / (product - 1.0) if product > 1.0 else None,
            torque_limit=None if limit is None else float(limit[i])))
        if product <= 1.0:
            report.failures.append(
                f"{axis}: phi*kp = {phi[i]:.6g} * {kp[i]:.6g} = {product:.6g} <= 1: "
                "the DC-gain condition phi_i kp_i > 1 fails (paper Assumption 4, gamma^2 < 1)")
    if report.dc_condition and not report.within_design_limit:
        report.warnings.append(
            f"gamma = {report.gamma:.4f} > {GAMMA_DESIGN_LIMIT} (GAMMA_DESIGN_LIMIT): stable, but "
            f"the margin 1 - gamma = {report.margin:.4f} is below the project's design margin")


def _check_definiteness(report: CertificateReport, kp, gamma_m) -> None:
    """Kp = diag(kp) > 0 and Gamma = Gamma^T > 0."""
    report.kp_eigenvalues = np.sort(kp).tolist()
    report.kp_positive_definite = bool(np.all(kp > 0) and np.all(np.isfinite(kp)))
    if not report.kp_positive_definite:
        report.failures.append(f"Kp = diag({kp.tolist()}) is not positive definite: "
                               "every kp_i must be > 0")
    finite = bool(np.all(np.isfinite(gamma_m)))
    symmetric = finite and np.allclose(gamma_m, gamma_m.T, rtol=1e-12, atol=1e-12)
    if not symmetric:
        report.gamma_eigenvalues = np.linalg.eigvals(gamma_m).tolist() if finite else []
        report.failures.append(f"Gamma = {gamma_m.tolist()} is not a finite symmetric matrix")
        return
    eigenvalues = np.linalg.eigvalsh(gamma_m)
    report.gamma_eigenvalues = eigenvalues.tolist()
    report.gamma_positive_definite = bool(eigenvalues.min() > 0)
    if not report.gamma_positive_definite:
        report.failures.append(f"Gamma is not positive definite: eigenvalues "
                               f"{np.round(eigenvalues, 6).tolist()} (all must be > 0)")


def _check_sni(report: CertificateReport, gamma_m, phi) -> None:
    """SNI of ``C(s)`` (continuous) and of the sampled filter the controller runs (discrete)."""
    report.sni_continuous = continuous_sni(gamma_m, phi)
    period = 1.0 / report.rate_hz
    report.sni_discrete = discrete_sni(discretise_filter(gamma_m, phi, period, report.discretisation))
    for check, what in ((report.sni_continuous, "C(s) = (sI + Gamma Phi)^-1 Gamma"),
                        (report.sni_discrete,
                         f"the sampled filter ({report.discretisation}, {report.rate_hz:g} Hz)")):
        if not check.passed:
            unit = "rad/s" if check.domain == "continuous" else "rad/sample"
            report.failures.append(
                f"{what} is not strictly negative imaginary: "
                f"{'unstable filter; ' if not check.stable else ''}smallest eigenvalue of "
                f"j[C - C^*] = {check.min_eigenvalue:.3g} at w = {check.at_frequency:.4g} {unit}")


# ----------------------------------------------------------------------------------------- loops
def _analyse_loops(report: CertificateReport, build, kp, gamma_m, phi, limit) -> None:
    """Per-axis loops when Gamma is diagonal, the coupled 3-axis loop otherwise."""
    diagonal = np.allclose(gamma_m, np.diag(np.diag(gamma_m)), rtol=0, atol=0)
    groups = [[i] for i in range(3)] if diagonal else [[0, 1, 2]]
    for group in groups:
        name = "+".join(AXES[i] for i in group)
        sub_gamma = gamma_m[np.ix_(group, group)]
        loop = _analyse_loop(report, build, name, kp[group], sub_gamma, phi[group], group, limit)
        report.loops.append(loop)
    report.sampled_stable = all(loop.sampled_stable for loop in report.loops)


def _loop_description(report: CertificateReport, latency: float) -> str:
    extra = f" + {latency * 1000:g} ms latency" if latency > 0 else ""
    through = ""
    if report.rate_loop is not None:
        through = (f", through the {report.rate_loop['flavour']} rate loop at "
                   f"{report.rate_loop_ticks * report.rate_hz:g} Hz")
    return (f"{report.rate_hz:g} Hz, {report.delay_samples} sample delay{extra}, "
            f"motor lag {report.motor_time_constant:g} s{through}")


def _analyse_loop(report, build, name, kp, gamma_m, phi, group, limit) -> LoopAnalysis:
    inertia = np.asarray(report.inertia)[group]
    if len(group) == 1:
        continuous = np.roots(characteristic_polynomial(kp[0], gamma_m[0, 0], phi[0], inertia[0]))
    else:
        continuous = np.linalg.eigvals(continuous_closed_loop(kp, gamma_m, phi, inertia))
    gain_args = (group, kp, gamma_m if len(group) > 1 else np.diag(gamma_m), phi, inertia,
                 report.motor_time_constant)
    latency = report.extra_latency_s + report.informative_latency_s
    ki = np.asarray(report.ki, dtype=float)[group]
    nominal = build(*gain_args, report.delay_samples, report.extra_latency_s,
                    report.discretisation, ki)
    delayed = build(*gain_args, report.delay_samples, latency, report.discretisation, ki)
    z = nominal.poles()
    s = equivalent_s_poles(z, nominal.period)
    z_late = delayed.poles()
    damping, natural = dominant_damping(s)
    analysis = LoopAnalysis(
        name=name, continuous_poles=sorted(continuous.tolist(), key=lambda p: -p.real),
        continuous_stable=bool(np.all(continuous.real < 0)),
        continuous_damping=dominant_damping(continuous)[0],
        sampled_poles=z.tolist(), sampled_s_poles=s.tolist(),
        sampled_radius=float(np.abs(z[0])), sampled_stable=bool(np.abs(z[0]) < 1.0),
        sampled_damping=damping, sampled_natural_frequency=natural,
        latency_radius=float(np.abs(z_late[0])), latency_stable=bool(np.abs(z_late[0]) < 1.0),
        latency_damping=dominant_damping(equivalent_s_poles(z_late, delayed.period))[0])
    if not analysis.sampled_stable:
        report.failures.append(
            f"{name}: the sampled closed loop ({_loop_description(report, report.extra_latency_s)}) "
            f"is unstable: max |z| = {analysis.sampled_radius:.4f} >= 1")
    elif not analysis.latency_stable:
        report.warnings.append(
            f"{name}: with {report.informative_latency_s * 1000:g} ms of extra latency the sampled "
            f"loop is unstable (max |z| = {analysis.latency_radius:.4f}); informative only")
    if report.predict_steps:
        _predict_steps(report, group, nominal, delayed, limit, analysis)
    return analysis


def _predict_steps(report, group, nominal, delayed, limit, analysis: LoopAnalysis) -> None:
    """Predicted 20 deg steps of each axis of a loop: linear, clipped, clipped with latency."""
    amplitude = math.radians(report.step_deg)
    sub_limit = None if limit is None else limit[group]
    for index, axis_index in enumerate(group):
        axis = report.axes[axis_index]
        axis.loop = analysis.name
        if analysis.sampled_stable:
            axis.step_linear = step_response(nominal, index, amplitude)
            if sub_limit is not None:
                axis.step_clipped = step_response(nominal, index, amplitude, sub_limit)
        if analysis.latency_stable:
            axis.step_latency = step_response(delayed, index, amplitude, sub_limit)
        for label, step in (("linear", axis.step_linear), ("clipped", axis.step_clipped)):
            if step is not None and not step.settled:
                report.warnings.append(f"{axis.axis}: the {label} {report.step_deg:g} deg step has not "
                                       f"settled to 2% within {step.horizon:.1f} s")
