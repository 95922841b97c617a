"""The thesis' published results, shown next to ours in the reports (display only).

Nothing here feeds a computation: these are the numbers chapter 5 (and section 2.1)
prints, with the place they are printed, so that a report can say "thesis: -3 dB at
5 Hz" beside the measured value. Units as the keys say (mm, s, Hz, MPa, rev/s,
mm^3/(s MPa), N s/mm).
"""

from __future__ import annotations

from typing import Any

__all__ = ["PUBLISHED", "published"]

PUBLISHED: dict[str, dict[str, dict[str, Any]]] = {
    "step": {
        "pump": {"where": "5.2, Table 5-1, Figure 5-9 (2 Hz); Table 5-2, Figure 5-10 (10 Hz)",
                 "gains": {2.0: [0.0962, -0.0604, 1.5912], 10.0: [0.4809, -0.0595, 1.6657]},
                 "time_constant_s": {2.0: 0.0795, 10.0: 0.016},
                 "steady_state_error_mm": {2.0: 0.15},
                 "overshoot_pct": {10.0: 5.4},
                 "note": "61.5 % of the 20 mm change at t = T (2 Hz); 0.15 mm steady-state "
                         "error (0.75 %); 5.4 % overshoot at 10 Hz"},
        "valve": {"where": "5.3, Table 5-3, Figure 5-11 (2 Hz); Table 5-4, Figure 5-12 (10 Hz)",
                  "gains_extension": {2.0: [0.0449, -0.0317, -0.7588],
                                      10.0: [0.2246, -0.0312, 0.7936]},
                  "gains_retraction": {2.0: [0.0629, -0.0443, -1.0602],
                                       10.0: [0.3145, -0.0437, 1.1090]},
                  "time_constant_s": {2.0: 0.130, 10.0: 0.035},
                  "model_time_constant_s": {2.0: 0.087},
                  "note": "real system 130 ms (nonlinear model 87 ms, linear design 80 ms) "
                          "at 2 Hz; 35 ms at 10 Hz"},
    },
    "closedloop": {
        "pump": {"where": "5.4.3, Table 5-5, Figures 5-17..5-24",
                 "bandwidth_hz": 5.0, "gains": [0.2405, -0.0601, -1.6191],
                 "filter_error_low_mm": 0.2, "filter_error_high_mm": 0.5,
                 "p_a_MPa": 4.0, "p_b_MPa": 8.0, "max_speed_rps": 8.0,
                 "note": "-3 dB at 5 Hz; filter error about 0.2 mm at 1 Hz and 0.5 mm at "
                         "10 Hz; chamber pressures about 4 and 8 MPa for a 12 MPa sum"},
        "valve": {"where": "5.4.5, Table 5-6, Figures 5-28..5-32",
                  "bandwidth_hz": 5.0, "gains_extension": [0.1132, -0.0315, 0.7719],
                  "gains_retraction": [0.1573, -0.0441, 1.0784],
                  "filter_error_low_mm": 0.3, "filter_error_high_mm": 0.5,
                  "note": "-3 dB at 5 Hz; filter error about 0.3 mm at 1 Hz and 0.5 mm at "
                          "10 Hz; the model departs from the rig at high frequency"},
    },
    "openloop": {
        "pump": {"where": "5.4.2, Figures 5-14..5-16", "slope_db_per_decade": -20.0,
                 "natural_frequency_hz": 295.0,
                 "note": "integrator (-20 dB/dec); theoretical resonance about 295 Hz; the "
                         "cylinder creeps upwards during the test"},
        "valve": {"where": "5.4.4, Figures 5-25..5-27", "slope_db_per_decade": -20.0,
                  "natural_frequency_hz": 316.0, "phase_deg": -90.0,
                  "note": "integrator, -90 deg; resonance about 316 Hz; at low frequency the "
                          "measured response follows the retraction curve"},
    },
    "leakage": {
        "pump": {"where": "5.1.1, (5.5)-(5.6), Figures 5-3/5-4", "c_i": 1097.0, "c_e": 120.0,
                 "n1o_rps": 0.5, "n2o_rps": -0.42, "p_a_MPa": 5.05, "p_b_MPa": 9.74,
                 "note": "one open-loop operating point found by trial and error; the "
                         "cylinder moved 2 mm in 33 s"},
    },
    "friction": {
        "pump": {"where": "5.1.2, Figures 5-5..5-8", "b": 2.6, "inertial_max_N": 17.0,
                 "note": "b = 2.6 N s/mm from the bins above 20 mm/s; stick-slip and "
                         "hysteresis at low speed; inertial force at most about 17 N"},
    },
    "compare": {
        "cp": {"where": "2.1, (2.10)-(2.12), Figure 2-4", "max_efficiency": 0.385,
               "relief_loss": 0.423, "metering_loss": 0.192,
               "note": "a constant-pressure valve circuit delivers at most 38.5 % of the "
                       "pump power to the load"},
    },
}


def published(section: str, key: str) -> dict[str, Any]:
    """The published values of ``section`` (``step``, ``closedloop``...) for ``key``
    (``pump``, ``valve``, ``cp``); ``{}`` when the thesis has none."""
    return PUBLISHED.get(section, {}).get(key, {})
