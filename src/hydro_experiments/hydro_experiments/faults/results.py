"""The campaign's results: the checks and measurements of a scenario, its result, and the
JSON report (``hydro faults --json``).

A scenario makes two kinds of checks. A *check* is its safety behaviour (outputs safe, a
trip and its reason, nothing lost, a count): the scenario passes when it made at least one
and all held. A *timing target* is a wall-clock figure (a loop rate, a reaction time with
a tight slack): reported with the measurements, in the report and in ``observed`` when
missed, but not what a scenario's pass depends on — on a machine shared with other work
they measure the machine.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ScenarioResult", "Checks", "jsonable", "report_json"]


@dataclass(frozen=True)
class ScenarioResult:
    """What one scenario expected, observed and concluded.

    Attributes
    ----------
    scenario, expected, observed : str
    passed : bool
    seconds : float
        Wall time of the scenario [s].
    details : dict
        The measurements, every check (``checks``: list of [text, passed]) and every
        timing target (``timing``: list of [text, met]).
    """

    scenario: str
    expected: str
    observed: str
    passed: bool
    seconds: float
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (``hydro faults --json``)."""
        return {"scenario": self.scenario, "expected": self.expected,
                "observed": self.observed, "passed": self.passed,
                "seconds": round(self.seconds, 2), "details": jsonable(self.details)}


class Checks:
    """The checks, timing targets and measurements of one scenario.

    ``check(ok, text)`` records one check; ``timing(ok, text)`` one timing target;
    ``value(key, v)`` one measurement. A scenario passes when it made at least one check
    and all passed (timing targets are reported, see the module docstring).
    """

    def __init__(self) -> None:
        self.items: list[tuple[str, bool]] = []
        self.timings: list[tuple[str, bool]] = []
        self.values: dict[str, Any] = {}

    def check(self, ok: Any, text: str) -> bool:
        self.items.append((text, bool(ok)))
        return bool(ok)

    def timing(self, ok: Any, text: str) -> bool:
        """Record a timing target (reported, not judged)."""
        self.timings.append((text, bool(ok)))
        return bool(ok)

    def value(self, key: str, v: Any) -> Any:
        self.values[key] = v
        return v

    @property
    def passed(self) -> bool:
        return bool(self.items) and all(ok for _, ok in self.items)

    def failed(self) -> list[str]:
        return [text for text, ok in self.items if not ok]

    def timings_missed(self) -> list[str]:
        return [text for text, ok in self.timings if not ok]

    def details(self) -> dict[str, Any]:
        return {**self.values, "checks": [[t, ok] for t, ok in self.items],
                "timing": [[t, ok] for t, ok in self.timings]}


def jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return round(v, 6) if math.isfinite(v) else str(v)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value


def report_json(results: Sequence[ScenarioResult]) -> str:
    """The campaign's JSON report: a list of :meth:`ScenarioResult.to_dict` objects."""
    return json.dumps([r.to_dict() for r in results], indent=1)
