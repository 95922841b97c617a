# hydro-servo: calibration of the thesis rig (Caliskan 2009, section 3.1), volts <-> units.
# Schema: hydro_daq.calibration (module docstring). Units are the thesis' units named by
# the signal catalogue (hydro_daq.signals): mm, MPa (gauge), rev/s, V.
# Each channel: unit, range (engineering range the map must cover), signal_V (the
# transducer's / drive's electrical span), and one of linear {gain, offset} | linear
# {points} | table {volts, values}. Replace the nominal values by the rig's measured ones.
version: 1
channels:
  position:
    unit: mm
    range: [0.0, 100.0]
    signal_V: [0.0, 10.0]
    linear: {points: [[0.0, 0.0], [10.0, 100.0]]}
    note: Balluff BTL, 0-10 V over its 0-100 mm stroke (section 3.1)
  pressure_a:
    unit: MPa
    range: [0.0, 40.0]
    signal_V: [0.0, 10.0]
    linear: {points: [[0.0, 0.0], [10.0, 40.0]]}
    note: >-
      Stauff SPT B0400, 0-400 bar as 4-20 mA, Weidmueller WAS4 to 0-10 V (section 3.1):
      0 V = 4 mA = 0 bar, 10 V = 20 mA = 400 bar; below 0 V means below 4 mA (wire break)
  pressure_b:
    unit: MPa
    range: [0.0, 40.0]
    signal_V: [0.0, 10.0]
    linear: {points: [[0.0, 0.0], [10.0, 40.0]]}
    note: as pressure_a
  pressure_s:
    unit: MPa
    range: [0.0, 40.0]
    signal_V: [0.0, 10.0]
    linear: {points: [[0.0, 0.0], [10.0, 40.0]]}
    note: as pressure_a
  pump1_speed:
    unit: rev/s
    range: [-50.0, 50.0]
    signal_V: [-10.0, 10.0]
    table: {volts: [-10.0, 0.0, 10.0], values: [-50.0, 0.0, 50.0]}
    note: >-
      TECO JSDA analog speed monitor, assumed set to the command scale (+-10 V =
      +-3000 rpm); a look-up table as in the thesis' RTWT model (Figure 5-1): measure it
  pump2_speed:
    unit: rev/s
    range: [-50.0, 50.0]
    signal_V: [-10.0, 10.0]
    table: {volts: [-10.0, 0.0, 10.0], values: [-50.0, 0.0, 50.0]}
    note: as pump1_speed
  pump1_speed_command:
    unit: rev/s
    range: [-50.0, 50.0]
    signal_V: [-10.0, 10.0]
    linear: {gain: 5.0, offset: 0.0}
    note: >-
      servo drive analog speed command, 300 rpm/V = 5 rev/s per V (10 V = 3000 rpm);
      default_calibration() takes the gain from pump_circuit.drive_command_rpm_per_V
  pump2_speed_command:
    unit: rev/s
    range: [-50.0, 50.0]
    signal_V: [-10.0, 10.0]
    linear: {gain: 5.0, offset: 0.0}
    note: as pump1_speed_command
  supply_speed_command:
    unit: rev/s
    range: [-50.0, 50.0]
    signal_V: [-10.0, 10.0]
    linear: {gain: 5.0, offset: 0.0}
    note: valve circuit, both servomotors from DAC1OUT; as pump1_speed_command
  spool_command:
    unit: V
    range: [-10.0, 10.0]
    signal_V: [-10.0, 10.0]
    linear: {gain: 1.0, offset: 0.0}
    note: Bosch 4WRPH reference spool position command +-10 V (Table 3-4)
  spool_position:
    unit: V
    range: [-10.0, 10.0]
    signal_V: [-10.0, 10.0]
    linear: {gain: 1.0, offset: 0.0}
    note: valve driver LVDT feedback output (b22, ref. b24), +-10 V = +-100 % spool
