# A third rig for the online identification's check (docs/experiments.md): C_i -18 %,
# C_e -17 %, b +23 %, E -12 %, K_v +15 % from the thesis' values; the thesis' 0.4 MPa
# pressure transducers.
pump_circuit:
  internal_leakage_mm3_per_s_MPa: 900.0
  external_leakage_a_mm3_per_s_MPa: 100.0
  external_leakage_b_mm3_per_s_MPa: 100.0
valve_circuit:
  flow_gain_mm3_per_s_V_sqrtMPa: 24500.0
load:
  viscous_friction_N_s_per_mm: 3.2
oil:
  bulk_modulus_MPa: 1150.0
