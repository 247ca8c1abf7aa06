"""The position spans' setpoint trim: it integrates only the steady hold (setpoint still, error within the
zone), stays bounded, leaves NaN axes alone, restarts on engagement; and in the full SITL it takes the
shipped policy's own steady offset out of a hover flown on ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.copter.control.position_trim import STILL_MPS, ZONE_M, PositionTrim
from flightstack.copter.control.setpoints import PositionSetpoint
from flightstack.vehicle_state import VehicleState
from sitl.eval_scenarios import ControllerSpec, make_sim, record, take_off

DT_S = 0.01


def _state(pos) -> VehicleState:
    return VehicleState(pos_ned_m=np.asarray(pos, float), vel_ned_mps=np.zeros(3),
                        quat=np.array([0.0, 0.0, 0.0, 1.0]), rate_frd_radps=np.zeros(3))


def test_the_trim_integrates_only_the_steady_hold_and_is_bounded():
    trim = PositionTrim()
    sp = PositionSetpoint(np.array([1.0, 2.0, -10.0]), 0.3)
    out = trim.update(sp, _state([1.0, 2.0, -10.0]), 0.5, 0.3, DT_S)
    assert out is sp                                        # no error, no trim: the setpoint as it is
    out = trim.update(sp, _state([0.9, 2.0 - 2 * ZONE_M, -9.98]), 0.5, 0.3, DT_S)
    np.testing.assert_allclose(trim.trim_ned_m, [0.1 * 0.5 * DT_S, 0.0, -0.02 * 0.5 * DT_S])
    np.testing.assert_allclose(out.pos_ned_m, sp.pos_ned_m + trim.trim_ned_m)
    assert out.yaw_rad == sp.yaw_rad and out is not sp
    moving = PositionSetpoint(sp.pos_ned_m, 0.3, vel_ff_ned_mps=np.array([2 * STILL_MPS, 0.0, 0.0]))
    before = trim.trim_ned_m.copy()
    out = trim.update(moving, _state([0.9, 2.0, -9.98]), 0.5, 0.3, DT_S)
    np.testing.assert_array_equal(trim.trim_ned_m, before)  # a moving setpoint: held, still applied
    np.testing.assert_allclose(out.pos_ned_m, sp.pos_ned_m + before)
    for _ in range(2000):
        trim.update(sp, _state([0.9, 2.0, -9.9]), 5.0, 0.3, DT_S)
    np.testing.assert_allclose(trim.trim_ned_m, [0.3, 0.0, -0.3])
    nan_sp = PositionSetpoint(np.array([np.nan, 2.0, -10.0]), 0.0)
    trim.reset()
    out = trim.update(nan_sp, _state([0.9, 2.0, -9.9]), 0.5, 0.3, DT_S)
    assert trim.trim_ned_m[0] == 0.0 and np.isnan(out.pos_ned_m[0])
    trim.update(sp, _state([0.9, 2.0, -9.9]), 0.0, 0.3, DT_S)
    np.testing.assert_allclose(trim.trim_ned_m, [0.0, 0.0, -0.1 * 0.5 * DT_S])   # gain 0: nothing more


@pytest.mark.parametrize("gain_per_s, offset_range_m", [(0.0, (0.005, 0.02)), (None, (0.0, 0.002))])
def test_the_trim_takes_the_shipped_policys_offset_out_of_a_hover_on_truth(gain_per_s, offset_range_m):
    """The shipped policy alone hovers ~9 mm off the setpoint (its own bias, the same in the batched
    simulator); with the default trim the mean offset over the 10 s after a 5 s settle is under 2 mm."""
    with make_sim(ControllerSpec("policy", "models/policies/position_mixer.pt"), 1, state_source="truth") as sim:
        if gain_per_s is not None:
            sim.autopilot.params.set("NN_POS_I", gain_per_s)
        assert take_off(sim, 5.0)
        truth, _, sp = record(sim, 10.0)
        assert sim.autopilot.controller == "neural"
    offset_m = float(np.linalg.norm((truth - sp).mean(axis=0)))
    assert offset_range_m[0] <= offset_m <= offset_range_m[1]
