"""SI conversion between the models' thesis units and the SI of topics, bags and files.

Models work in mm, MPa (gauge), rev/s, V; topics and records carry m, Pa, rad/s, V
(REP 103). ``sensor_msgs/FluidPressure`` is absolute pressure by definition: add
``AMBIENT_PA`` to a gauge pressure when publishing, remove it when reading. This module
has no ROS dependency, so records and analysis can use it anywhere.

Every package takes its conversion factors from here; each is written once. A factor
is used the way it is written: ``*`` for a ``X_PER_Y`` that turns Y into X, ``/`` for
its inverse (:func:`m_to_mm` divides by ``M_PER_MM``). ``x / 60.0`` and ``x * (1 / 60)``
differ in the last bit for some ``x``, so a conversion keeps the operation it had:
the lockstep node graph must compute bit for bit what ``hydro simulate`` computes.
``MM_PER_M`` and ``MPA_PER_PA`` are the multipliers the analysis and figures use
(``x * MM_PER_M``, not always equal to :func:`m_to_mm` ``(x)``).
"""

from __future__ import annotations

import math

__all__ = ["M_PER_MM", "MM_PER_M", "M2_PER_MM2", "M3_PER_MM3", "PA_PER_MPA", "MPA_PER_PA",
           "W_PER_MPA_MM3_S", "TWO_PI", "RAD_S_PER_REV_S", "RPM_PER_REV_S", "AMBIENT_PA",
           "NS_PER_S", "SAMPLE_PERIOD_NS",
           "mm_to_m", "m_to_mm", "mpa_to_pa", "pa_to_mpa", "rev_s_to_rad_s", "rad_s_to_rev_s",
           "rpm_to_rev_s", "gauge_mpa_to_absolute_pa", "absolute_pa_to_gauge_mpa", "Wire"]

M_PER_MM = 1e-3
"""[m/mm]."""
MM_PER_M = 1.0 / M_PER_MM
"""[mm/m], exactly 1000.0 (also mm/s^2 per m/s^2)."""
M2_PER_MM2 = 1e-6
"""[m^2/mm^2]."""
M3_PER_MM3 = 1e-9
"""[m^3/mm^3]."""
PA_PER_MPA = 1e6
"""[Pa/MPa]."""
MPA_PER_PA = 1.0 / PA_PER_MPA
"""[MPa/Pa], exactly 1e-6."""
W_PER_MPA_MM3_S = 1e-3
"""Hydraulic power: MPa * mm^3/s = N mm/s = 1e-3 W."""
TWO_PI = 2.0 * math.pi
"""[rad/rev]; also [rad/s] per [Hz]."""
RAD_S_PER_REV_S = TWO_PI
"""[rad/s] per [rev/s]."""
RPM_PER_REV_S = 60.0
"""[rpm] per [rev/s] (data sheets give pump speeds in rpm, the models use rev/s)."""
AMBIENT_PA = 101325.0
"""Ambient pressure [Pa] between gauge (models) and absolute (FluidPressure)."""
NS_PER_S = 1_000_000_000
"""[ns/s] of integer-nanosecond stamps."""
SAMPLE_PERIOD_NS = 1_000_000
"""The sample period of the graph and of bags [ns]: 1 kHz, the thesis' RTWT rate."""


def mm_to_m(x):  # type: ignore[no-untyped-def]
    """[mm] -> [m] (floats or arrays)."""
    return x * M_PER_MM


def m_to_mm(x):  # type: ignore[no-untyped-def]
    """[m] -> [mm]."""
    return x / M_PER_MM


def mpa_to_pa(p):  # type: ignore[no-untyped-def]
    """[MPa] -> [Pa], both gauge."""
    return p * PA_PER_MPA


def pa_to_mpa(p):  # type: ignore[no-untyped-def]
    """[Pa] -> [MPa], both gauge."""
    return p / PA_PER_MPA


def rev_s_to_rad_s(n):  # type: ignore[no-untyped-def]
    """[rev/s] -> [rad/s]."""
    return n * RAD_S_PER_REV_S


def rad_s_to_rev_s(w):  # type: ignore[no-untyped-def]
    """[rad/s] -> [rev/s]."""
    return w / RAD_S_PER_REV_S


def rpm_to_rev_s(n):  # type: ignore[no-untyped-def]
    """[rpm] -> [rev/s] (also rpm/V -> rev/s/V)."""
    return n / RPM_PER_REV_S


def gauge_mpa_to_absolute_pa(p):  # type: ignore[no-untyped-def]
    """Gauge [MPa] (models) -> absolute [Pa] (sensor_msgs/FluidPressure)."""
    return p * PA_PER_MPA + AMBIENT_PA


def absolute_pa_to_gauge_mpa(p):  # type: ignore[no-untyped-def]
    """Absolute [Pa] (sensor_msgs/FluidPressure) -> gauge [MPa] (models)."""
    return (p - AMBIENT_PA) / PA_PER_MPA


class Wire:
    """What a value becomes after a trip through a topic: to SI and back, bit for bit.

    The node graph converts at every message boundary (e.g. mm -> m -> mm, which is not
    the identity in floating point); the offline simulator passes its values through
    these at the same points, so a lockstep graph and ``hydro simulate`` give the same
    numbers. :class:`hydro_msgs_py.interface.Messages` converts with the functions of
    this module, which makes both sides the same arithmetic.
    """

    @staticmethod
    def length_mm(x: float) -> float:
        """A position [mm] or velocity [mm/s] through a JointState in m or m/s."""
        return m_to_mm(mm_to_m(x))

    @staticmethod
    def pressure_mpa(p: float) -> float:
        """A gauge pressure [MPa] through a FluidPressure (absolute Pa)."""
        return absolute_pa_to_gauge_mpa(gauge_mpa_to_absolute_pa(p))

    @staticmethod
    def speed_rev_s(n: float) -> float:
        """A pump speed [rev/s] through a JointState velocity in rad/s."""
        return rad_s_to_rev_s(rev_s_to_rad_s(n))

    @staticmethod
    def load_pressure_mpa(p_load: float, area_b_mm2: float) -> float:
        """A load pressure [MPa] through the estimate's load force A_B p_L [N]."""
        return (p_load * area_b_mm2) / area_b_mm2
