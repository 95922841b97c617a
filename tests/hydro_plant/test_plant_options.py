"""The thesis' future-work plant options (6.3): servomotor dead band, speed-dependent
leakage. Off by default; on, they change the pump flows as documented."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hydro_plant.errors import ParameterError
from hydro_plant.model import N_STATES, model_coefficients, pump_flows, rig_rhs
from hydro_plant.params import RigParams

STATE = np.array([[50.0, 0.0, 4.4, 7.6, 0.0, 0.0, 0.0]])  # at rest, p_sum 12 MPa


def _rhs(params: RigParams, command: tuple[float, float]) -> np.ndarray:
    out = np.empty((1, N_STATES))
    rig_rhs(STATE.copy(), np.array(command), model_coefficients(params, "pump"), out)
    return out[0]


def test_options_are_off_by_default() -> None:
    c = model_coefficients(RigParams(), "pump")
    assert c.dead_band == 0.0 and c.leak_speed == 0.0


@pytest.mark.parametrize("command", [(0.5, -0.9), (-0.99, 0.2)])
def test_commands_within_the_dead_band_do_not_turn_the_pumps(command) -> None:
    rig = RigParams().with_values({"pump_circuit": {"motor_dead_band_rpm": 60.0}})  # 1 rev/s
    assert_allclose(_rhs(rig, command), _rhs(RigParams(), (0.0, 0.0)), rtol=0, atol=0)


def test_commands_outside_the_dead_band_are_unchanged() -> None:
    rig = RigParams().with_values({"pump_circuit": {"motor_dead_band_rpm": 60.0}})
    assert_allclose(_rhs(rig, (3.0, -2.0)), _rhs(RigParams(), (3.0, -2.0)), rtol=0, atol=0)


def test_leakage_grows_with_speed_as_documented() -> None:
    gain = 0.5
    rig = RigParams().with_values({"pump_circuit": {"leakage_speed_gain": gain}})
    plain, fast = model_coefficients(RigParams(), "pump"), model_coefficients(rig, "pump")
    pa, pb = 4.4, 7.6
    # at standstill the leakage is the thesis' (3.15)-(3.17)
    assert pump_flows(pa, pb, 0.0, 0.0, fast) == pump_flows(pa, pb, 0.0, 0.0, plain)
    n = plain.max_speed  # both pumps at full speed: leakage times (1 + gain)
    d = plain.displacement * n
    q_a0, q_b0 = pump_flows(pa, pb, n, n, plain)
    q_a, q_b = pump_flows(pa, pb, n, n, fast)
    assert_allclose(q_a - 2 * d, (1 + gain) * (q_a0 - 2 * d), rtol=1e-12)
    assert_allclose(q_b - d, (1 + gain) * (q_b0 - d), rtol=1e-12)


def test_a_negative_dead_band_is_refused() -> None:
    with pytest.raises(ParameterError, match="motor_dead_band_rpm"):
        RigParams().with_values({"pump_circuit": {"motor_dead_band_rpm": -1.0}})
