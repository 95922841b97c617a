# hydro-servo: channel map of the VALVE controlled circuit on the NI 6025E (thesis Appendix D,
# "Valve Controlled System NI 6025E Data Acquisition Card Connections" and "Servo
# Proportional Valve Driver Connections", SCB-100 pins). Schema: hydro_daq.channels.
#
# Inputs RSE as in the pump map (transducer grounds and the driver's LVDT feedback
# reference b24 go to AIGND, DAQ pin 1). The valve driver's command input is differential
# on its side: z20 Signal Input <- DAC0OUT (pin 20), b20 Signal Input Ref <- AOGND (pin 23)
# (the scanned card table labels that row "Valve Gnd z20"; the driver table says b20).
version: 1
circuit: valve
device: Dev1
card: {model: NI PCI-6025E, ai_channels: 16, ao_channels: 2, do_ports: 4,
       do_lines_per_port: 8, bits: 12, range_V: [-10.0, 10.0]}
timing:
  sample_rate_Hz: 1000.0
  buffer_samples: 1000
  read_timeout_s: 0.1
  max_backlog_samples: 1
inputs:
  pressure_a: {channel: Dev1/ai1, terminal: RSE, range_V: [-10.0, 10.0], pin: 5,
               wire_break_below_V: -0.5, note: "Press. Trns. A, ACH1"}
  pressure_b: {channel: Dev1/ai2, terminal: RSE, range_V: [-10.0, 10.0], pin: 7,
               wire_break_below_V: -0.5, note: "Press. Trns. B, ACH2"}
  pressure_s: {channel: Dev1/ai3, terminal: RSE, range_V: [-10.0, 10.0], pin: 9,
               wire_break_below_V: -0.5, note: "Press. Trns. S, ACH3 (valve supply)"}
  spool_position: {channel: Dev1/ai6, terminal: RSE, range_V: [-10.0, 10.0], pin: 15,
                   note: "Valve Sp. Pos, ACH6 <- driver b22 LVDT feedback, ref. b24 -> AIGND"}
  position: {channel: Dev1/ai15, terminal: RSE, range_V: [-10.0, 10.0], pin: 18,
             wire_break_below_V: -0.5, note: "Position Trns, ACH15"}
outputs:
  spool_command: {channel: Dev1/ao0, range_V: [-10.0, 10.0], safe_V: 0.0, pin: 20,
                  note: "Valve Sp., DAC0OUT -> driver z20; ref. AOGND pin 23 -> b20; 0 V = centred"}
  supply_speed_command: {channel: Dev1/ao1, range_V: [-10.0, 10.0], safe_V: 0.0, pin: 21,
                         note: "Servo Mt. 1-2, DAC1OUT: both supply pumps; 0 V = stopped.
                           The scan puts Srv. Mts. Gnd on the row of pin 22 (RESERVED):
                           use AOGND, pin 23"}
digital:
  # Not in the thesis: its valve driver enable (z16, "Enable 10 V") came from a manual switch
  # fed by the driver's own 10 V (z32). Chosen: DIO1 (pin 27) sinks a relay whose contact is
  # in series with that switch (the switch stays as a manual stop); DIO0 (pin 25) the servo-on
  # of the supply pump drives; DIO2 (pin 29) the heartbeat. Active low, as in the pump map.
  drive_enable: {line: Dev1/port0/line0, active_low: true, pin: 25,
                 note: "DIO0: supply pump servo drives servo-on via relay (chosen)"}
  valve_enable: {line: Dev1/port0/line1, active_low: true, pin: 27,
                 note: "DIO1: relay in series with the z32 -> z16 enable switch (chosen)"}
  heartbeat: {line: Dev1/port0/line2, active_low: false, pin: 29,
              note: "DIO2: toggled every cycle for the external watchdog relay (chosen)"}
watchdog:
  # As in the pump map: no device watchdog timer on the 6025E; the external relay on the
  # heartbeat line is the hardware watchdog and must be wired before arming.
  device_timer: false
  timeout_s: 0.05
  heartbeat: heartbeat
