"""Every node's parameter schema refuses what it does not allow, without starting a node.

One unit test of the specs (``resolve_parameters``, what ``declare`` runs at start-up)
for every parameter of every executable; that a node really stops with exit status 2
on such a value is tested once per executable by a start-up test
(``tests/hydro_experiments/test_graph.py``, ``tests/hydro_daq/test_node.py``,
``tests/hydro_bag``).
"""

from __future__ import annotations

from typing import Any

import pytest

from hydro_experiments.node_docs import NODES, node_specs
from hydro_msgs_py.errors import ParameterError
from hydro_msgs_py.node_support import ParamSpec, StringListSpec, resolve_parameters


def bad_values(s: ParamSpec) -> list[Any]:
    """Values the spec must refuse, derived from what it allows."""
    if isinstance(s, StringListSpec):
        return ["/a", [1, 2]]
    kind = s.kind
    out: list[Any] = []
    if s.choices:
        out.append("no_such_choice" if kind is str else -12345)
    if kind is bool:
        return out + ["yes", 1]
    if kind is str:
        return out + [3]
    if kind in (int, float):
        out += ["text", True]
        if kind is int:
            out.append(1.5)
        else:
            out.append(float("nan"))
        if s.minimum is not None:
            out.append(s.minimum if s.exclusive_minimum else s.minimum - 1)
        if s.maximum is not None:
            out.append(s.maximum + 1)
        return out
    out += ["text", [float("inf")]]  # a list of numbers
    if s.length is not None:
        out.append([0.0] * (s.length + 1))
    if s.minimum is not None:
        out.append([s.minimum - 1] * (s.length or 1))
    return out


CASES = [(exe, s, bad) for exe in NODES for s in node_specs(exe) for bad in bad_values(s)]


@pytest.mark.parametrize("exe", list(NODES))
def test_the_defaults_are_allowed(exe: str) -> None:
    specs = node_specs(exe)
    assert resolve_parameters(specs, {}, node_name=exe) == {s.name: s.default for s in specs}
    for s in specs:  # and each default given explicitly
        assert s.check(s.default) == s.default


@pytest.mark.parametrize("exe, spec, bad", CASES,
                         ids=[f"{e}-{s.name}-{b!r}" for e, s, b in CASES])
def test_a_value_the_spec_does_not_allow_is_refused_naming_it(exe: str, spec: ParamSpec,
                                                               bad: Any) -> None:
    with pytest.raises(ParameterError, match=f"parameter '{spec.name}' = .* is not allowed "
                                             r"\(allowed: "):
        resolve_parameters(node_specs(exe), {spec.name: bad}, node_name=exe)


@pytest.mark.parametrize("exe", list(NODES))
def test_an_unknown_parameter_is_refused_listing_the_allowed_ones(exe: str) -> None:
    specs = node_specs(exe)
    with pytest.raises(ParameterError, match="unknown parameter.s. 'no_such' for node") as err:
        resolve_parameters(specs, {"no_such": 1}, node_name=exe)
    assert all(s.name in str(err.value) for s in specs)


def test_ros_own_parameters_are_not_unknown() -> None:
    specs = node_specs("plant_node")
    values = resolve_parameters(specs, {"use_sim_time": True,
                                        "qos_overrides./clock.publisher.depth": 1},
                                node_name="plant")
    assert "use_sim_time" not in values
