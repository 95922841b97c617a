# A rig that differs from the thesis' in every identified parameter (the online
# identification's check, docs/experiments.md): C_i +28 %, C_e -25 %, b +35 %, E -15 %,
# K_v -16 %; the thesis' 0.4 MPa pressure transducers.
pump_circuit:
  internal_leakage_mm3_per_s_MPa: 1400.0
  external_leakage_a_mm3_per_s_MPa: 90.0
  external_leakage_b_mm3_per_s_MPa: 90.0
valve_circuit:
  flow_gain_mm3_per_s_V_sqrtMPa: 18000.0
load:
  viscous_friction_N_s_per_mm: 3.5
oil:
  bulk_modulus_MPa: 1100.0
