"""A live law change (``retuned``): the new gains, and the state carried on (4.69)."""

from __future__ import annotations

import numpy as np
import pytest

from hydro_controller.laws import LawConfig, PumpLaw, ValveLaw, make_law
from hydro_plant.params import RigParams

P = RigParams()
BEFORE = LawConfig(bandwidth_hz=5.0, dead_band=0.05)
AFTER = LawConfig(bandwidth_hz=8.0, dead_band=0.02)
# (x_ref [mm], x [mm], x_dot [mm/s], p_L [MPa]): extend, then retract past the dead band
HISTORY = [(52.0, 50.0, 0.0, 1.0), (50.0, 51.0, 4.0, 1.0), (48.0, 50.5, 2.0, 1.0)]
NEXT = [(50.0, 50.2, 0.5, 1.0), (51.0, 50.0, -0.2, 1.0), (50.0, 50.0, 0.0, 1.0)]


def law_with_history(mode: str) -> PumpLaw | ValveLaw:
    law = make_law(P, mode, BEFORE)
    for sample in HISTORY:
        law.command(*sample)
    return law


def changed_as_the_node_did(old: PumpLaw | ValveLaw, mode: str) -> PumpLaw | ValveLaw:
    """The controller node's former ``on_change``: a new law, its state poked in."""
    law = make_law(P, mode, AFTER)
    if mode == "valve":
        law.extending, law.previous = old.extending, old.previous
    law.status = old.status
    return law


def commands(law: PumpLaw | ValveLaw) -> list:
    return [np.copy(law.command(*sample)) for sample in NEXT]


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_a_retuned_law_continues_as_the_node_continued(mode: str) -> None:
    expected = changed_as_the_node_did(law_with_history(mode), mode)
    old = law_with_history(mode)
    retuned = old.retuned(P, AFTER)
    assert type(retuned) is type(old)
    np.testing.assert_allclose(commands(retuned), commands(expected), rtol=0, atol=1e-12)
    assert retuned.status == expected.status
    assert retuned.status is old.status  # the node's diagnostics keep counting


def test_the_valve_law_keeps_its_gain_set_across_the_change() -> None:
    old = law_with_history("valve")
    assert not old.extending and old.previous < 0  # retracting (4.69)
    retuned = old.retuned(P, AFTER)
    fresh = make_law(P, "valve", AFTER)  # u_{-1} = 0: would start on K_ext
    assert (retuned.extending, retuned.previous) == (old.extending, old.previous)
    sample = NEXT[0]
    assert retuned.command(*sample) != pytest.approx(fresh.command(*sample), abs=1e-6)
    assert retuned.status.switches == old.status.switches  # no switch at the change


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_a_retuned_law_has_the_new_config_and_the_gains_of_a_new_design(mode: str) -> None:
    retuned = law_with_history(mode).retuned(P, AFTER)
    fresh = make_law(P, mode, AFTER)
    assert retuned.config == AFTER
    names = ("K",) if mode == "pump" else ("K_ext", "K_ret")
    for name in names:
        np.testing.assert_allclose(getattr(retuned, name), getattr(fresh, name), rtol=1e-12)
        assert not np.allclose(getattr(retuned, name),
                               getattr(make_law(P, mode, BEFORE), name), rtol=1e-3)
