"""A gyro that dies in flight, over real UDP, with the attitude from either source.

The SITL's ATTITUDE comes from PX4's attitude_estimator_q on its simulated IMU (the default), or
from an external system (``--attitude-source external``: motion capture). The service flies the
installed default config (actuator mode) and holds level; the gyro reads 0 from
:data:`GYRO_DIES_AT` s of SITL time. What docs/bench.md §2e states, checked on the SITL's truth:

* estimator: the attitude the NI law reads integrates that gyro, so the vehicle is lost: its true
  tilt passes 45 deg within :data:`LOST_WITHIN_S` s of the gyro's death;
* external: the NI law never notices. The hold after the death is the hold before it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ni_mav.config import default_config_path, load_config
from ni_mav.service.testing import fly
from sitl.testing import running_sitl

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())
GYRO_DIES_AT = 6.0          #: SITL time of the gyro's death [s]
FLOWN_AFTER_S = 9.0         #: how long the flight goes on after it [s]
LOST_WITHIN_S = 8.0         #: the estimator case: true tilt beyond 45 deg within this [s]


def fly_through_the_gyro_death(tmp_path, *extra_args):
    end_ms = (GYRO_DIES_AT + FLOWN_AFTER_S) * 1000.0
    with running_sitl(faults=[f"gyro_dead@{GYRO_DIES_AT:g}"], truth_log=tmp_path / "truth.npz",
                      extra_args=extra_args) as vehicle:
        flight = fly(DEFAULT, vehicle.companion_url, log_dir=tmp_path, timeout=45,
                     until=lambda s: s.vehicle.attitude.boot_ms > end_ms)
    truth = np.load(vehicle.truth_log_path)
    time = truth["time"].ravel()
    euler = truth["euler"]
    tilt = np.degrees(np.arccos(np.clip(np.cos(euler[:, 0]) * np.cos(euler[:, 1]), -1, 1)))
    return flight, time, tilt, np.degrees(euler[:, 0])


def test_with_the_estimator_a_dead_gyro_is_lost_within_seconds(tmp_path):
    flight, time, tilt, _ = fly_through_the_gyro_death(tmp_path)
    assert flight.report.loop["ticks"] > 0
    before = (time > GYRO_DIES_AT - 3.0) & (time < GYRO_DIES_AT)
    assert tilt[before].max() < 3.0, "not holding level before the gyro died"
    after = time >= GYRO_DIES_AT
    beyond = np.flatnonzero(after & (tilt > 45.0))
    assert beyond.size, f"still flying: largest tilt after the death {tilt[after].max():.1f} deg"
    lost_after = time[beyond[0]] - GYRO_DIES_AT
    assert lost_after < LOST_WITHIN_S, f"tilt passed 45 deg only {lost_after:.2f} s after"


def test_with_an_external_attitude_the_ni_law_does_not_notice_a_dead_gyro(tmp_path):
    flight, time, tilt, roll = fly_through_the_gyro_death(tmp_path, "--attitude-source",
                                                          "external")
    assert flight.report.loop["failsafes"] == 0, flight.service.machine.history
    before = (time > GYRO_DIES_AT - 3.0) & (time < GYRO_DIES_AT)
    after = (time > GYRO_DIES_AT) & (time < GYRO_DIES_AT + FLOWN_AFTER_S - 0.5)
    assert time.max() > GYRO_DIES_AT + FLOWN_AFTER_S - 0.5, "the flight ended early"
    rms_before = math.sqrt(np.mean(roll[before] ** 2))
    rms_after = math.sqrt(np.mean(roll[after] ** 2))
    assert tilt[after].max() < 1.0
    assert rms_after == pytest.approx(rms_before, abs=0.1), (rms_before, rms_after)
