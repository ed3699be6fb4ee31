"""sitl.harness.batched_loop: the batched NI closed loop against the scalar harness."""

from __future__ import annotations

import numpy as np
import pytest

from ni_mav.config import default_config_path, load_config
from ni_mav.control.batched_ni import BatchedNIController
from ni_mav.control.ni import NIAttitudeController
from ni_mav.mixer import Mixer
from sitl.harness.batched_loop import mix, run_batched
from sitl.harness.harness import run_closed_loop
from sitl.harness.scenarios import get_scenario
from sitl.vehicle.batched_dynamics import BatchedQuadrotor
from sitl.vehicle.sensors import SensorConfig

CONFIG = load_config(default_config_path())


def test_one_batched_vehicle_flies_the_scalar_harness_run_to_1e_9():
    scenario = get_scenario("roll-step")
    law = NIAttitudeController.from_config(CONFIG.controller, CONFIG.loop.rate_hz)
    scalar = run_closed_loop(law, "builtin", CONFIG.airframe, scenario,
                             sensors=SensorConfig.ideal())
    batch = run_batched(BatchedNIController.from_config(3, CONFIG.controller, CONFIG.loop.rate_hz),
                        BatchedQuadrotor(CONFIG.airframe, 3), CONFIG.airframe,
                        scenario.reference, scenario.duration)
    assert not batch.diverged.any()
    for i in range(3):
        np.testing.assert_allclose(batch.attitude[:, i], scalar.attitude_true, rtol=0, atol=1e-9)


def test_vehicles_of_their_own_fly_their_own_runs_and_the_lost_are_counted():
    n = 4
    law = BatchedNIController.from_config(n, CONFIG.controller, CONFIG.loop.rate_hz)
    plant = BatchedQuadrotor(CONFIG.airframe, n, inertia_scale=[1.0, 2.0, 0.1, 1.0],
                             mass_scale=[1.0, 1.0, 1.0, 1.2])
    run = run_batched(law, plant, CONFIG.airframe, get_scenario("roll-step").reference, 3.0)
    final = np.degrees(run.attitude[-1, :, 0])
    assert final[0] == pytest.approx(20.0, abs=0.3) and final[1] == pytest.approx(20.0, abs=1.0)
    assert run.diverged.tolist() == [False, False, True, False]   # a tenth of the inertia
    assert 0.5 < run.diverged_at[2] < 3.0
    assert np.all(run.attitude[-1, 2] == run.attitude[-2, 2])      # frozen once lost


@pytest.mark.parametrize("controls", [[0.3, -0.2, 0.1, 0.5], [1.0, 1.0, 1.0, 0.9],
                                      [-0.9, 0.4, -1.0, 0.05], [0.0, 0.0, 0.8, 0.5]])
def test_the_batched_mixer_is_the_mixer(controls):
    mixer = CONFIG.airframe.mixer
    assert isinstance(mixer, Mixer)
    batched = mix(np.asarray(mixer.table), np.array([controls, controls]))
    np.testing.assert_allclose(batched[1], mixer.motor_commands(controls), atol=1e-12)
