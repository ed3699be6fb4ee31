"""Rates mode at configure: the vehicle's own rate loop, read, and the gains certified through it.

In ``rates`` mode the NI law drives the autopilot's rate loop (:mod:`ni_mav.analysis.rate_loop`),
so the gains are only as stable as that loop lets them be. The configurator reads every parameter
of it (:func:`ni_mav.analysis.rate_loop_params.rate_loop_param_names`: PX4 ``MC_*RATE_P/I/D/K/FF``
and ``IMU_*``; ArduPilot ``ATC_RAT_*``, ``ATC_ANG_*_P``, ``INS_GYRO_FILTER``, ``SCHED_LOOP_RATE``)
at once, logs what was read and what fell back to the autopilot's default, and certifies the
config's gains through that loop (:func:`ni_mav.analysis.certificate.certify`). Gains that fail
are refused (the service stops, ``run`` exits 2) unless ``[controller] allow_uncertified``, which
logs it loudly. Pure: the reading is the configurator's.
"""

from __future__ import annotations

import logging

import numpy as np

from ni_mav.analysis.certificate import certify
from ni_mav.analysis.rate_loop import RateLoop
from ni_mav.config import RATES_CONFIG_NAMES
from ni_mav.errors import ConfigError

log = logging.getLogger(__name__)



def describe_reading(loop: RateLoop) -> str:
    """What was read from the vehicle and what fell back, in one line."""
    defaulted = sorted(name for name, where in loop.sources.items() if where != "vehicle")
    read = len(loop.sources) - len(defaulted)
    text = f"rates mode: the vehicle's {loop.describe()} ({read} of {len(loop.sources)} read"
    return text + (f"; the autopilot's defaults for {', '.join(defaulted)})" if defaulted else ")")


def encoder_rate_p(loop: RateLoop, configured, from_file: bool) -> tuple[float, float, float]:
    """The P the rates encoder divides by: the loop's ``K P`` (PX4's ``MC_*RATE_K`` scales P),
    unless the config sets ``rate_loop_p`` (which then wins, as for P alone)."""
    if from_file:
        return tuple(float(p) for p in configured)
    return tuple(float(p) for p in loop.proportional)


def check_rates_gains(config, airframe, loop: RateLoop, rate_p) -> None:
    """Certify ``config``'s gains through ``loop``; log the verdict, raise when refused.

    Parameters
    ----------
    config : ni_mav.config.Config
    airframe : ni_mav.airframe.Airframe
        The airframe as the vehicle flies it (its mixer's torque per unit).
    loop : RateLoop
        The vehicle's rate loop.
    rate_p : array_like of 3
        What the encoder divides by.

    Raises
    ------
    ni_mav.errors.ConfigError
        The gains are not certified through the vehicle's loop and ``allow_uncertified`` is off.
    """
    report = certify(config, loop, service_rate_p=rate_p, predict_steps=False,
                     effectiveness=np.diag(airframe.control_effectiveness))
    radius = max(analysis.sampled_radius for analysis in report.loops) if report.loops else np.nan
    if report.certified:
        log.info("rates mode: the gains are certified through the vehicle's rate loop "
                 "(sampled max |z| = %.5f)", radius)
        return
    failures = "; ".join(report.failures)
    if config.controller.allow_uncertified:
        log.warning("!!! rates mode: the gains are NOT certified through the vehicle's rate loop "
                    "(%s); flying them because [controller] allow_uncertified = true", failures)
        return
    raise ConfigError(config.source, "[controller] kp/gamma/phi",
                      f"{list(config.controller.kp)}/{np.diag(config.controller.gamma_matrix).tolist()}"
                      f"/{list(config.controller.phi)}",
                      f"gains certified through the vehicle's rate loop ({failures}). "
                      f"`ni-mav check CONFIG --autopilot-params FILE` with the vehicle's saved "
                      f"parameters shows the loop; configs/{RATES_CONFIG_NAMES[loop.flavour]} is certified on "
                      f"{'PX4' if loop.flavour == 'px4' else 'ArduCopter'}'s default rate loop")


__all__ = ["check_rates_gains", "describe_reading", "encoder_rate_p"]
