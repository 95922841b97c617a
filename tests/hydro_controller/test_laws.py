"""Control laws: the pump law of 3.2.1/4.3 and the switched valve law of (4.69)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydro_controller.design import design_pump, design_valve
from hydro_controller.laws import LawConfig, PumpLaw, ValveLaw, make_law
from hydro_plant.errors import ParameterError
from hydro_plant.linear import pump_analysis
from hydro_plant.params import RigParams

P = RigParams()
G = P.cylinder.gamma


def test_pump_dynamic_speeds_keep_n1_gamma_minus_1_n2() -> None:
    law = make_law(P, "pump", LawConfig(bandwidth_hz=5.0, static_load_compensation=False))
    a = pump_analysis(P)
    n2o, n1o = a.psi * 12.0, a.beta * a.psi * 12.0  # (3.37)-(3.39)
    n1, n2 = law.command(52.0, 50.0, 3.0, G * 4.0 - 8.0)
    K = design_pump(P, bandwidth_hz=5.0).K[0]
    n2_dyn = -(K[0] * (50.0 - 52.0) + K[1] * 3.0 + K[2] * (G * 4.0 - 8.0))
    assert n2 - n2o == pytest.approx(n2_dyn)
    assert n1 - n1o == pytest.approx((G - 1) * n2_dyn)  # (3.4)


def test_pump_at_rest_commands_exactly_the_offsets() -> None:
    law = make_law(P, "pump", LawConfig())
    pls = P.static_load_pressure_MPa
    n1, n2 = law.command(50.0, 50.0, 0.0, pls)
    assert (n1, n2) == pytest.approx((law.n1o, law.n2o))


def test_pump_saturation_keeps_the_speed_ratio_and_is_counted() -> None:
    law = make_law(P, "pump", LawConfig(bandwidth_hz=10.0))
    n1, n2 = law.command(100.0, -100.0, 0.0, G * 4.0 - 8.0)  # 200 mm error: 96 rev/s wanted
    limit = min(P.pump_circuit.max_speed_rpm, 10 * P.pump_circuit.drive_command_rpm_per_V) / 60
    assert max(abs(n1), abs(n2)) == pytest.approx(limit)
    assert n1 - law.n1o == pytest.approx((G - 1) * (n2 - law.n2o))
    assert law.status.saturated == 1


def test_pump_open_loop_maps_volts_to_pump_2_speed() -> None:
    law = make_law(P, "pump", LawConfig(law="open_loop"))
    n1, n2 = law.command(2.0, 50.0, 0.0, G * 4.0 - 8.0)  # 2 V
    assert n2 - law.n2o == pytest.approx(2.0 * P.pump_circuit.drive_command_rpm_per_V / 60)


def _valve(dead_band: float = 0.0) -> ValveLaw:
    return make_law(P, "valve", LawConfig(bandwidth_hz=5.0, dead_band=dead_band))


def test_valve_gain_set_follows_the_sign_of_the_previous_command() -> None:
    law = _valve()
    d = design_valve(P, bandwidth_hz=5.0)
    pls = P.static_load_pressure_MPa
    u1 = law.command(51.0, 50.0, 0.0, pls)  # u_{-1} = 0 >= 0: K_ext
    assert u1 == pytest.approx(d.extension.K[0][0] * 1.0)
    u2 = law.command(49.0, 50.0, 0.0, pls)  # u_{k-1} > 0: still K_ext
    assert u2 == pytest.approx(-d.extension.K[0][0] * 1.0)
    u3 = law.command(49.0, 50.0, 0.0, pls)  # u_{k-1} < 0: K_ret
    assert u3 == pytest.approx(-d.retraction.K[0][0] * 1.0)
    assert law.status.switches == 1


def test_valve_dead_band_adds_hysteresis_and_zeroes_small_commands() -> None:
    law = _valve(dead_band=0.05)
    pls = P.static_load_pressure_MPa
    law.command(50.2, 50.0, 0.0, pls)  # +0.023 V with K_ext: inside the band
    assert law.previous > 0
    u = law.command(49.9, 50.0, 0.0, pls)  # -0.011 V: no switch within the band
    assert u == 0.0 and law.extending and law.status.switches == 0


def test_valve_command_saturates_at_10_volts() -> None:
    law = _valve()
    u = law.command(100.0, 0.0, 0.0, G - 2.0)
    assert u == 10.0 and law.status.saturated == 1


def test_non_finite_estimate_gives_no_motion_command() -> None:
    v = _valve()
    assert v.command(50.0, math.nan, 0.0, G - 2.0) == 0.0
    p = make_law(P, "pump", LawConfig())
    n1, n2 = p.command(50.0, math.nan, 0.0, G * 4.0 - 8.0)
    assert (n1, n2) == pytest.approx((p.n1o, p.n2o))  # pressure loop only


@pytest.mark.parametrize("kwargs, match", [
    (dict(law="pid"), "law = 'pid' is not allowed"),
    (dict(bandwidth_hz=-1.0), "bandwidth = -1.0 Hz is out of range"),
    (dict(p_sum=50.0), "p_sum = 50.0 MPa is out of range"),
    (dict(dead_band=2.0), "dead_band = 2.0 V is out of range"),
    (dict(design="fast"), "design = 'fast' is not allowed"),
])
def test_invalid_law_settings_are_refused(kwargs, match) -> None:
    with pytest.raises(ParameterError, match=match):
        LawConfig(**kwargs)


def test_unknown_mode_is_refused() -> None:
    with pytest.raises(ParameterError, match="mode = 'hydraulic'"):
        make_law(P, "hydraulic")


def test_pump_law_is_a_pumplaw() -> None:
    assert isinstance(make_law(P, "pump"), PumpLaw)
    assert np.all(np.isfinite(make_law(P, "pump").K))


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_reference_outside_the_stroke_is_held_inside(mode: str) -> None:
    law = make_law(P, mode, LawConfig(reference_margin=2.0))
    pls = P.static_load_pressure_MPa
    far = law.command(250.0, 98.0, 0.0, pls)  # 250 mm: beyond the 100 mm stroke
    law2 = make_law(P, mode, LawConfig(reference_margin=2.0))
    at_limit = law2.command(98.0, 98.0, 0.0, pls)
    assert np.allclose(far, at_limit)  # the same as asking for the limit (98 mm)
    assert law.status.reference_clamped == 1 and law2.status.reference_clamped == 0
