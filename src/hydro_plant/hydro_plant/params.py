"""Rig parameters: the physical description of the test set-up, validated, in the thesis' units.

The defaults are those of the thesis' rig (section 3.1, Table 3-7, and the
identified values of 5.1.1-5.1.2). Values are given in the units of Table 3-7
(mm, mm^2, mm^3, MPa, kg, N s/mm, mm^3/rev, mm^3/(s MPa)); every key names its unit.

A YAML file holds the same sections and keys (``hydro params show`` prints them);
a file may give only the keys it changes. Unknown sections or keys, non-numbers
and out-of-range values are refused with a :class:`~hydro_plant.errors.ParameterError`
that names the key and the allowed range.

Notes on values that are not printed in the thesis
--------------------------------------------------
* ``internal_leakage_mm3_per_s_MPa`` defaults to 1097, the identified value (5.6):
  Table 3-7 prints 1027, but the pump results of the thesis (Table 3-5, (4.31),
  (4.44), Tables 5-1/5-2/5-5) all follow from 1097.
* Chamber volumes are the volumes (cylinder plus lines) at the initial position
  ``initial_position_mm`` (Table 3-7 gives them for x_in = 50 mm); the nonlinear
  models change them with the position (Figure 3-11).
* The servo drive command scale (rpm per volt), the supply line volume, the relief
  valve gradient, the check valves, the end stops and the friction beyond viscous are
  properties of the rig that the thesis does not quantify; the defaults are
  plausible values for the named components and are documented key by key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from hydro_msgs_py.units import rpm_to_rev_s
from hydro_plant.errors import ConfigFileError, ParameterError

__all__ = [
    "Cylinder",
    "Load",
    "Oil",
    "PumpCircuit",
    "ValveCircuit",
    "Sensors",
    "RigParams",
    "load_params",
    "params_from_dict",
    "params_to_yaml",
    "save_params",
]

def _p(default: float, doc: str, *, gt: float | None = None, ge: float | None = None,
       lt: float | None = None, le: float | None = None) -> Any:
    """A parameter field with its documentation and allowed range."""
    return field(default=default, metadata={"doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le})


def _range_text(meta: dict[str, Any]) -> str:
    lower = f"> {meta['gt']:g}" if meta["gt"] is not None else (
        f">= {meta['ge']:g}" if meta["ge"] is not None else "")
    upper = f"< {meta['lt']:g}" if meta["lt"] is not None else (
        f"<= {meta['le']:g}" if meta["le"] is not None else "")
    return " and ".join(t for t in (lower, upper) if t) or "any finite number"


def _chamber_volume(default: float, chamber: str) -> Any:
    """A circuit's volume of chamber ``chamber`` and its lines [mm^3] (Table 3-7)."""
    return _p(default, f"chamber {chamber} + lines at the initial position, Table 3-7", gt=0)


def _rev_s(rpm_field: str, doc: str) -> property:
    """A read-only view of the rpm parameter ``rpm_field`` in rev/s."""
    return property(lambda self: rpm_to_rev_s(getattr(self, rpm_field)), doc=doc)


class _Section:
    """Validation shared by all parameter sections (frozen dataclasses)."""

    section_name: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            key = f"{self.section_name}.{f.name}"
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"{key} = {value!r} is not a number "
                                     f"(allowed: {_range_text(f.metadata)})")
            value = float(value)
            object.__setattr__(self, f.name, value)
            m = f.metadata
            ok = math.isfinite(value)
            ok = ok and (m["gt"] is None or value > m["gt"])
            ok = ok and (m["ge"] is None or value >= m["ge"])
            ok = ok and (m["lt"] is None or value < m["lt"])
            ok = ok and (m["le"] is None or value <= m["le"])
            if not ok:
                raise ParameterError(f"{key} = {value!r} is out of range (allowed: {_range_text(m)})")


@dataclass(frozen=True)
class Cylinder(_Section):
    """Single-rod (differential) cylinder, Table 3-3."""

    section_name = "cylinder"
    piston_diameter_mm: float = _p(50.0, "piston (bore) diameter, Table 3-3", gt=0)
    rod_diameter_mm: float = _p(35.0, "rod diameter, Table 3-3; smaller than the piston", gt=0)
    stroke_mm: float = _p(100.0, "stroke, Table 3-3; position 0 = fully retracted", gt=0)
    initial_position_mm: float = _p(50.0, "initial position x_in, Table 3-7", ge=0)
    end_stop_stiffness_N_per_mm: float = _p(1.0e5, "contact stiffness of the stroke end stops", gt=0)
    end_stop_damping_N_s_per_mm: float = _p(70.0, "contact damping of the stroke end stops", ge=0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.rod_diameter_mm >= self.piston_diameter_mm:
            raise ParameterError(
                f"cylinder.rod_diameter_mm = {self.rod_diameter_mm!r} must be smaller than "
                f"cylinder.piston_diameter_mm = {self.piston_diameter_mm!r}")
        if self.initial_position_mm > self.stroke_mm:
            raise ParameterError(
                f"cylinder.initial_position_mm = {self.initial_position_mm!r} is out of range "
                f"(allowed: 0 to cylinder.stroke_mm = {self.stroke_mm!r})")

    @property
    def area_a_mm2(self) -> float:
        """Cap-end piston area A_A [mm^2] (Table 3-7: 1963.5)."""
        return math.pi / 4.0 * self.piston_diameter_mm ** 2

    @property
    def area_b_mm2(self) -> float:
        """Rod-end annulus area A_B [mm^2] (Table 3-7: 1001.4)."""
        return math.pi / 4.0 * (self.piston_diameter_mm ** 2 - self.rod_diameter_mm ** 2)

    @property
    def gamma(self) -> float:
        """Area ratio gamma = A_A / A_B, Eq. (3.3)."""
        return self.area_a_mm2 / self.area_b_mm2


@dataclass(frozen=True)
class Load(_Section):
    """Moving mass, friction and gravity, section 3.1 and Eq. (3.23)."""

    section_name = "load"
    mass_kg: float = _p(12.3, "steel plate 11.6 kg plus piston, section 3.1", gt=0)
    viscous_friction_N_s_per_mm: float = _p(2.6, "viscous friction coefficient b, 5.1.2", ge=0)
    gravity_m_per_s2: float = _p(9.81, "gravity along the rod (vertical rig); 0 for horizontal",
                                 ge=0, le=100)
    coulomb_friction_N: float = _p(0.0, "Coulomb friction (off by default; 5.1.2 stick-slip)", ge=0)
    static_friction_N: float = _p(0.0, "static (breakaway) friction, >= Coulomb; 0 = off", ge=0)
    stribeck_velocity_mm_per_s: float = _p(5.0, "Stribeck velocity of the friction curve", gt=0)
    stick_velocity_mm_per_s: float = _p(0.05, "Karnopp stick band: |v| below this sticks", gt=0)

    @property
    def mass_t(self) -> float:
        """Mass in tonnes, the mass unit of the thesis' N-mm-s system."""
        return self.mass_kg / 1000.0

    @property
    def friction_enabled(self) -> bool:
        """True when Coulomb or static friction is modelled."""
        return self.coulomb_friction_N > 0.0 or self.static_friction_N > 0.0


@dataclass(frozen=True)
class Oil(_Section):
    """Hydraulic oil, Table 3-1 (Shell Tellus 37)."""

    section_name = "oil"
    bulk_modulus_MPa: float = _p(1300.0, "effective bulk modulus E, Table 3-1", gt=0)
    density_kg_per_m3: float = _p(875.0, "density at 15 C, Table 3-1", gt=0)


@dataclass(frozen=True)
class PumpCircuit(_Section):
    """Two variable-speed internal gear pumps in closed circuit ("circuit 4"), section 3.2."""

    section_name = "pump_circuit"
    volume_a_mm3: float = _chamber_volume(172030.0, "A")
    volume_b_mm3: float = _chamber_volume(91842.0, "B")
    displacement_mm3_per_rev: float = _p(15600.0, "effective displacement D_P, Table 3-2", gt=0)
    internal_leakage_mm3_per_s_MPa: float = _p(1097.0, "C_i, identified (5.6); see module notes",
                                               ge=0)
    external_leakage_a_mm3_per_s_MPa: float = _p(120.0, "C_ea, identified (5.5)", ge=0)
    external_leakage_b_mm3_per_s_MPa: float = _p(120.0, "C_eb, identified (5.5)", ge=0)
    max_speed_rpm: float = _p(3900.0, "maximum pump speed, Table 3-2 (as a pump)", gt=0)
    motor_time_constant_s: float = _p(0.0, "servomotor speed lag (6.3); 0 = ideal speed source",
                                      ge=0, le=1)
    drive_command_rpm_per_V: float = _p(300.0, "servo drive analog speed command scale "
                                        "(10 V = 3000 rpm rated speed)", gt=0)
    check_valve_cracking_MPa: float = _p(0.05, "check valves tank -> lines: no line falls below "
                                         "-cracking", ge=0, le=0.1)
    motor_natural_frequency_hz: float = _p(
        0.0, "servomotor as a second-order speed loop (6.3): its natural frequency; "
        "0 = off (excludes motor_time_constant_s)", ge=0, le=1000)
    motor_damping_ratio: float = _p(0.7, "damping ratio of the second-order speed loop "
                                    "(motor_natural_frequency_hz > 0)", gt=0, le=10)
    motor_dead_band_rpm: float = _p(0.0, "servomotor speed dead band (6.3): speed commands "
                                    "within +- this do not turn the pump; 0 = none", ge=0)
    leakage_speed_gain: float = _p(0.0, "speed-dependent pump leakage (6.3): each pump's leakage "
                                   "coefficients times 1 + gain |n| / max speed; 0 = none",
                                   ge=0, le=10)

    max_speed_rev_s = _rev_s("max_speed_rpm",
                             "Maximum pump speed [rev/s] (Table 3-2: 3900 rpm = 65 rev/s).")
    motor_dead_band_rev_s = _rev_s("motor_dead_band_rpm", "Servomotor speed dead band [rev/s].")
    drive_command_rev_s_per_V = _rev_s("drive_command_rpm_per_V",
                                       "Servo drive speed command scale [rev/s per V] "
                                       "(300 rpm/V = 5 rev/s per V).")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.motor_natural_frequency_hz > 0 and self.motor_time_constant_s > 0:
            raise ParameterError(
                f"pump_circuit.motor_natural_frequency_hz = {self.motor_natural_frequency_hz!r} "
                f"and pump_circuit.motor_time_constant_s = {self.motor_time_constant_s!r} are "
                f"both set (allowed: one speed loop, first or second order)")


@dataclass(frozen=True)
class ValveCircuit(_Section):
    """Zero-lapped servo solenoid valve at constant supply pressure, section 3.3."""

    section_name = "valve_circuit"
    volume_a_mm3: float = _chamber_volume(154387.0, "A")
    volume_b_mm3: float = _chamber_volume(82455.0, "B")
    flow_gain_mm3_per_s_V_sqrtMPa: float = _p(21380.0, "valve flow gain K_v, Eq. (3.65), "
                                              "Table 3-7", gt=0)
    max_command_V: float = _p(10.0, "spool command range +-, Table 3-4", gt=0)
    laminar_transition_MPa: float = _p(0.5, "orifice flow is linear below this pressure drop "
                                       "(keeps the square root's slope finite at 0)", gt=0, le=2)
    spool_bandwidth_Hz: float = _p(0.0, "spool dynamics, 2nd order (about 70 Hz, Fig. 3-3); "
                                   "0 = ideal", ge=0, le=1000)
    spool_damping: float = _p(0.7, "damping ratio of the spool dynamics", gt=0, le=5)
    relief_pressure_MPa: float = _p(8.3, "relief valve set pressure, held while the whole "
                                    "supply flow passes it (5.4.5)", gt=0)
    relief_conductance_mm3_per_s_MPa: float = _p(1.0e6, "relief valve flow per MPa of pressure "
                                                 "(its cracking pressure follows)", gt=0)
    supply_volume_mm3: float = _p(2.5e5, "pump outlets + lines to the valve P port", gt=0)
    supply_pump_speed_rpm: float = _p(1000.0, "constant speed of each of the two supply pumps "
                                      "(5.3: always excess flow)", ge=0)

    supply_pump_speed_rev_s = _rev_s("supply_pump_speed_rpm",
                                     "Speed of each of the two supply pumps [rev/s].")


@dataclass(frozen=True)
class Sensors(_Section):
    """Transducers: noise variances (4.114) and resolutions (section 3.1)."""

    section_name = "sensors"
    position_noise_variance_mm2: float = _p(2.3635e-2, "R_11, Eq. (4.114)", ge=0)
    pressure_a_noise_variance_MPa2: float = _p(5.77e-3, "R_22, Eq. (4.114)", ge=0)
    pressure_b_noise_variance_MPa2: float = _p(6.55e-3, "R_33, Eq. (4.114)", ge=0)
    supply_pressure_noise_variance_MPa2: float = _p(6.55e-3, "as chamber B (same transducer type)",
                                                    ge=0)
    position_resolution_mm: float = _p(0.01, "Balluff BTL resolution, section 3.1; 0 = none", ge=0)
    pressure_resolution_MPa: float = _p(0.4, "Stauff SPT resolution as stated in section 3.1 "
                                        "(4 bar); 0 = none", ge=0)
    speed_noise_variance_rps2: float = _p(1.0e-4, "servo drive speed feedback noise", ge=0)


_SECTIONS: dict[str, type] = {
    "cylinder": Cylinder,
    "load": Load,
    "oil": Oil,
    "pump_circuit": PumpCircuit,
    "valve_circuit": ValveCircuit,
    "sensors": Sensors,
}
_MODE_SECTIONS = {"pump": ("pump_circuit",), "valve": ("valve_circuit",)}


@dataclass(frozen=True)
class RigParams:
    """The complete, validated parameter set of the rig.

    Attributes
    ----------
    cylinder, load, oil, pump_circuit, valve_circuit, sensors
        The sections; each is a frozen dataclass validated when built.
    """

    cylinder: Cylinder = field(default_factory=Cylinder)
    load: Load = field(default_factory=Load)
    oil: Oil = field(default_factory=Oil)
    pump_circuit: PumpCircuit = field(default_factory=PumpCircuit)
    valve_circuit: ValveCircuit = field(default_factory=ValveCircuit)
    sensors: Sensors = field(default_factory=Sensors)

    def __post_init__(self) -> None:
        cyl = self.cylinder
        travel_out = cyl.stroke_mm - cyl.initial_position_mm
        for name in ("pump_circuit", "valve_circuit"):
            circuit = getattr(self, name)
            dead_a = circuit.volume_a_mm3 - cyl.area_a_mm2 * cyl.initial_position_mm
            dead_b = circuit.volume_b_mm3 - cyl.area_b_mm2 * travel_out
            if dead_a <= 0:
                raise ParameterError(
                    f"{name}.volume_a_mm3 = {circuit.volume_a_mm3!r} leaves no oil in chamber A "
                    f"at x = 0 (allowed: > A_A * x_in = "
                    f"{cyl.area_a_mm2 * cyl.initial_position_mm:.1f})")
            if dead_b <= 0:
                raise ParameterError(
                    f"{name}.volume_b_mm3 = {circuit.volume_b_mm3!r} leaves no oil in chamber B "
                    f"at full stroke (allowed: > A_B * (stroke - x_in) = "
                    f"{cyl.area_b_mm2 * travel_out:.1f})")
        if self.load.static_friction_N and self.load.static_friction_N < self.load.coulomb_friction_N:
            raise ParameterError(
                f"load.static_friction_N = {self.load.static_friction_N!r} must be >= "
                f"load.coulomb_friction_N = {self.load.coulomb_friction_N!r} (or 0 = off)")

    def replace(self, **sections: Any) -> RigParams:
        """Return a copy with some sections replaced (``params.replace(load=...)``)."""
        return replace(self, **sections)

    def with_values(self, values: dict[str, dict[str, float]]) -> RigParams:
        """Return a copy with the given ``{section: {key: value}}`` changed (validated)."""
        return params_from_dict(values, base=self)

    @property
    def static_load_pressure_MPa(self) -> float:
        """Static load pressure p_Ls = m g / A_B, Eq. (3.25) [MPa]."""
        return self.load.mass_kg * self.load.gravity_m_per_s2 / self.cylinder.area_b_mm2


def params_from_dict(data: Any, *, base: RigParams | None = None,
                     source: str = "parameters") -> RigParams:
    """Build a :class:`RigParams` from ``{section: {key: value}}``, over ``base`` (defaults).

    Raises
    ------
    ParameterError
        For an unknown section or key, a non-number or an out-of-range value.
    """
    base = base or RigParams()
    if data is None:
        return base
    if not isinstance(data, dict):
        raise ConfigFileError(f"{source}: expected a mapping of sections "
                              f"({', '.join(_SECTIONS)}), got {type(data).__name__}")
    sections: dict[str, Any] = {}
    for section, values in data.items():
        if section not in _SECTIONS:
            raise ParameterError(f"{source}: unknown section {section!r} "
                                 f"(allowed: {', '.join(_SECTIONS)})")
        cls = _SECTIONS[section]
        if not isinstance(values, dict):
            raise ConfigFileError(f"{source}: section {section!r} must be a mapping of keys")
        allowed = [f.name for f in fields(cls)]
        for key in values:
            if key not in allowed:
                raise ParameterError(f"{source}: unknown key {section}.{key} "
                                     f"(allowed: {', '.join(allowed)})")
        sections[section] = replace(getattr(base, section), **values)
    return replace(base, **sections)


def load_params(path: str | Path | None) -> RigParams:
    """Load a YAML parameter file (``None`` gives the defaults)."""
    if path is None or str(path) == "":
        return RigParams()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigFileError(f"cannot read parameter file {str(path)!r}: {err.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigFileError(f"parameter file {str(path)!r} is not valid YAML: "
                              f"{str(err).splitlines()[0]}") from None
    return params_from_dict(data, source=str(path))


def params_to_yaml(params: RigParams | None = None, *, mode: str | None = None) -> str:
    """The parameter set as commented YAML, in the schema :func:`load_params` accepts.

    Parameters
    ----------
    params
        The set to write (defaults when ``None``).
    mode
        ``"pump"`` or ``"valve"`` leaves out the other drive's circuit section.
    """
    params = params or RigParams()
    if mode not in (None, "pump", "valve"):
        raise ParameterError(f"mode = {mode!r} is not allowed (allowed: pump, valve)")
    skip = set()
    if mode is not None:
        skip = {s for m, secs in _MODE_SECTIONS.items() if m != mode for s in secs}
    lines = ["# hydro-servo rig parameters, in the units of the thesis' Table 3-7.",
             "# Each key names its unit; a file may give only the keys it changes.",
             "# Load with --params FILE (hydro) or the params_file node parameter."]
    for name, cls in _SECTIONS.items():
        if name in skip:
            continue
        section = getattr(params, name)
        lines.append(f"{name}:  # {(cls.__doc__ or '').splitlines()[0]}")
        for f in fields(cls):
            value = getattr(section, f.name)
            lines.append(f"  {f.name}: {value!r}  # {f.metadata['doc']}")
    return "\n".join(lines) + "\n"


def save_params(params: RigParams, path: str | Path, *, mode: str | None = None) -> None:
    """Write ``params`` as YAML to ``path``."""
    Path(path).write_text(params_to_yaml(params, mode=mode), encoding="utf-8")

