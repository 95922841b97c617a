# The other way from the thesis' rig in every identified parameter (docs/experiments.md):
# C_i -23 %, C_e +25 %, b -23 %, E +23 %, K_v +19 %; the thesis' 0.4 MPa transducers.
pump_circuit:
  internal_leakage_mm3_per_s_MPa: 850.0
  external_leakage_a_mm3_per_s_MPa: 150.0
  external_leakage_b_mm3_per_s_MPa: 150.0
valve_circuit:
  flow_gain_mm3_per_s_V_sqrtMPa: 25500.0
load:
  viscous_friction_N_s_per_mm: 2.0
oil:
  bulk_modulus_MPa: 1600.0
