"""Engineering results from run records: pure numpy/scipy, no ROS, no files, no plots.

Every function takes plain 1-D numpy arrays — 1 kHz records in SI units, as the
``.npz`` files of ``hydro simulate`` and the bags hold them — and returns frozen
dataclasses, floats or arrays. Each docstring names the units that come in and go
out; where a formula of the thesis wants mm or MPa the conversion happens inside.
Errors a user can cause raise :class:`hydro_plant.errors.HydroError`.

Modules
-------
frequency
    Frequency response: FFT ratio (Appendix C), averaged H1 with coherence, -3 dB
    bandwidth, phase at a frequency, the model's curve (5.4).
step
    Square-wave response metrics per edge and per direction (5.2-5.3).
filtering
    Filter performance: measured-minus-filtered statistics (4.5.5.1), errors against
    the truth in simulation.
identification
    Pump leakage coefficients from steady states (5.1.1), friction from a chirp (5.1.2).
energy
    Power and energy of the pump and valve drives; the constant-pressure valve
    circuit's theoretical limit (2.1).
"""

from __future__ import annotations

from hydro_experiments.analysis.energy import (
    PumpEnergy,
    ValveCircuitLimit,
    ValveEnergy,
    constant_pressure_valve_limit,
    pump_energy,
    valve_energy,
)
from hydro_experiments.analysis.filtering import (
    ErrorStatistics,
    TruthComparison,
    error_statistics,
    errors_against_truth,
    filter_error,
)
from hydro_experiments.analysis.frequency import (
    FrequencyResponse,
    bandwidth_hz,
    fft_response,
    h1_response,
    magnitude_at,
    model_response,
    phase_at,
)
from hydro_experiments.analysis.identification import (
    FrictionAnalysis,
    LeakageEstimate,
    friction_from_chirp,
    leakage_flow_balance,
    leakage_speed_ratio,
)
from hydro_experiments.analysis.step import (
    StepAnalysis,
    StepEdge,
    StepSummary,
    find_edges,
    step_response,
    summarise_edges,
)

__all__ = [
    "ErrorStatistics",
    "FrequencyResponse",
    "FrictionAnalysis",
    "LeakageEstimate",
    "PumpEnergy",
    "StepAnalysis",
    "StepEdge",
    "StepSummary",
    "TruthComparison",
    "ValveCircuitLimit",
    "ValveEnergy",
    "bandwidth_hz",
    "constant_pressure_valve_limit",
    "error_statistics",
    "errors_against_truth",
    "fft_response",
    "filter_error",
    "find_edges",
    "friction_from_chirp",
    "h1_response",
    "leakage_flow_balance",
    "leakage_speed_ratio",
    "magnitude_at",
    "model_response",
    "phase_at",
    "pump_energy",
    "step_response",
    "summarise_edges",
    "valve_energy",
]
