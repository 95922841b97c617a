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

from hydro_msgs_py.lazy import lazy_attributes

# The names below load their module on first use (PEP 562), so that a process that needs
# one module of the package (``hydro_analysis.runconfig`` in ``hydro launch`` and the
# nodes' start-up) does not import scipy's signal and stats for all of them.
_MODULE_OF = {
    **dict.fromkeys(("PumpEnergy", "ValveCircuitLimit", "ValveEnergy",
                     "constant_pressure_valve_limit", "pump_energy", "valve_energy"), "energy"),
    **dict.fromkeys(("ErrorStatistics", "TruthComparison", "error_statistics",
                     "errors_against_truth", "filter_error"), "filtering"),
    **dict.fromkeys(("FrequencyResponse", "bandwidth_hz", "fft_response", "h1_response",
                     "magnitude_at", "model_response", "phase_at"), "frequency"),
    **dict.fromkeys(("FrictionAnalysis", "LeakageEstimate", "dithered_pressure_sums",
                     "friction_from_chirp", "leakage_flow_balance", "leakage_speed_ratio",
                     "pooled_friction"), "identification"),
    **dict.fromkeys(("StepAnalysis", "StepEdge", "StepSummary", "find_edges", "step_response",
                     "summarise_edges"), "step"),
}

__all__ = sorted(_MODULE_OF)
__getattr__, __dir__ = lazy_attributes(__name__, globals(), _MODULE_OF)
