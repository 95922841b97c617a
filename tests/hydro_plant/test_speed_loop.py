"""The servomotor as a second-order speed loop (6.3, a plant option off by default):
its step response has the natural frequency and damping of its parameters, and with
it off the plant is the one without the option."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hydro_plant.errors import ParameterError
from hydro_plant.model import N_STATES
from hydro_plant.params import RigParams
from hydro_plant.plant import Plant

P = RigParams()


def _speed_step(f_n: float, zeta: float, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Pump 2's actual speed after a 2 rev/s command step [s], [rev/s]."""
    params = P.with_values({"pump_circuit": {"motor_natural_frequency_hz": f_n,
                                             "motor_damping_ratio": zeta}})
    plant = Plant(params, "pump", p_sum=0.0)
    n = int(round(duration / plant.dt))
    speed = np.empty(n)
    for k in range(n):
        plant.step([0.0, 2.0])
        speed[k] = plant.state[6]
    return (np.arange(n) + 1) * plant.dt, speed


@pytest.mark.parametrize(("f_n", "zeta"), [(40.0, 0.3), (25.0, 0.7), (60.0, 0.5)])
def test_step_response_is_the_second_order_loop_of_the_parameters(f_n: float, zeta: float
                                                                   ) -> None:
    t, speed = _speed_step(f_n, zeta, 0.2)
    w = 2 * math.pi * f_n
    wd = w * math.sqrt(1 - zeta ** 2)
    expected = 2.0 * (1 - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2)
                                                   * np.sin(wd * t)))
    # RK4 on the 1 ms grid against the closed form: well below 0.1 % of the step
    assert_allclose(speed, expected, atol=2e-3)
    # read back from the response: overshoot -> damping, time of the peak -> frequency
    peak = int(np.argmax(speed))
    overshoot = speed[peak] / 2.0 - 1.0
    zeta_read = -math.log(overshoot) / math.sqrt(math.pi ** 2 + math.log(overshoot) ** 2)
    f_read = math.pi / t[peak] / math.sqrt(1 - zeta_read ** 2) / (2 * math.pi)
    assert zeta_read == pytest.approx(zeta, abs=0.01)
    assert f_read == pytest.approx(f_n, rel=0.04)  # the peak is known to one 1 ms sample
    assert speed[-1] == pytest.approx(2.0, rel=1e-3)  # no steady-state error


def test_the_loop_adds_two_state_columns_only_when_on() -> None:
    on = Plant(P.with_values({"pump_circuit": {"motor_natural_frequency_hz": 30.0}}), "pump")
    off = Plant(P, "pump")
    assert on.state.shape == off.state.shape == (N_STATES,)
    assert on._X.shape == (1, N_STATES + 2) and off._X.shape == (1, N_STATES)


def test_with_the_loop_off_its_damping_changes_nothing() -> None:
    rng = np.random.default_rng(3)
    commands = rng.uniform(-5.0, 5.0, size=(300, 2))
    plants = [Plant(P.with_values({"pump_circuit": {"motor_damping_ratio": zeta}}), "pump")
              for zeta in (0.7, 0.2)]
    for plant in plants:
        for u in commands:
            plant.step(u)
    np.testing.assert_array_equal(plants[0].state, plants[1].state)


def test_a_first_and_a_second_order_loop_at_once_are_refused() -> None:
    with pytest.raises(ParameterError, match="motor_natural_frequency_hz"):
        P.with_values({"pump_circuit": {"motor_natural_frequency_hz": 30.0,
                                        "motor_time_constant_s": 0.01}})
