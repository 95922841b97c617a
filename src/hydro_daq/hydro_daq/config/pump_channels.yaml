# hydro-servo: channel map of the PUMP controlled circuit on the NI 6025E (thesis Appendix D,
# "Pump Controlled System NI 6025E Data Acquisition Card Connections", SCB-100 pins).
# Schema: hydro_daq.channels (module docstring). Volts only; units are in rig_calibration.yaml.
#
# Analog inputs are referenced single-ended (RSE): Appendix D wires "All Transducers" to
# AIGND (pins 1, 2) and uses ACH15 for the position, which cannot be a differential input
# on an E Series card (only ai0-ai7 are; ai15 is the negative input of ai7). In the scanned
# table the labels of pressures B and S straddle the rows of ACH2/ACH10 and ACH3/ACH11; if
# the rig has them differential, set terminal: DIFF on ai2/ai3 (ai10/ai11 stay free).
# All inputs use the +-10 V range: 0-10 V signals fit, and a broken 4-20 mA loop (0 mA)
# reads about -2.5 V after the WAS4, which a 0-10 V range would not show.
version: 1
circuit: pump
device: Dev1
card: {model: NI PCI-6025E, ai_channels: 16, ao_channels: 2, do_ports: 4,
       do_lines_per_port: 8, bits: 12, range_V: [-10.0, 10.0]}
timing:
  sample_rate_Hz: 1000.0      # 1 kHz, as the thesis' RTWT loop (section 3.1); paces the loop
  buffer_samples: 1000        # continuous AI buffer per channel (1 s)
  read_timeout_s: 0.1         # no sample within this is a fault
  max_backlog_samples: 1      # more unread samples after a read = the loop is late (fault)
inputs:
  pressure_a: {channel: Dev1/ai1, terminal: RSE, range_V: [-10.0, 10.0], pin: 5,
               wire_break_below_V: -0.5, note: "Press. Trns. A, ACH1; -0.5 V = 3.2 mA"}
  pressure_b: {channel: Dev1/ai2, terminal: RSE, range_V: [-10.0, 10.0], pin: 7,
               wire_break_below_V: -0.5, note: "Press. Trns. B, ACH2"}
  pressure_s: {channel: Dev1/ai3, terminal: RSE, range_V: [-10.0, 10.0], pin: 9,
               wire_break_below_V: -0.5, note: "Press. Trns. S, ACH3"}
  pump1_speed: {channel: Dev1/ai4, terminal: RSE, range_V: [-10.0, 10.0], pin: 11,
                note: "Servo M1 Sp, ACH4 (drive analog speed monitor)"}
  pump2_speed: {channel: Dev1/ai5, terminal: RSE, range_V: [-10.0, 10.0], pin: 13,
                note: "Servo M2 Sp, ACH5"}
  position: {channel: Dev1/ai15, terminal: RSE, range_V: [-10.0, 10.0], pin: 18,
             wire_break_below_V: -0.5,
             note: "Position Trns, ACH15; a 0-10 V output below -0.5 V is a fault (an open
               RSE input floats and is not always caught this way)"}
outputs:
  pump1_speed_command: {channel: Dev1/ao0, range_V: [-10.0, 10.0], safe_V: 0.0, pin: 20,
                        note: "Srv. Mt. 1, DAC0OUT; ground AOGND pin 23; 0 V = 0 rpm"}
  pump2_speed_command: {channel: Dev1/ao1, range_V: [-10.0, 10.0], safe_V: 0.0, pin: 21,
                        note: "Srv Mt 2, DAC1OUT; Appendix D grounds it on DGND pin 24,
                          AOGND pin 23 is the analog output reference"}
digital:
  # Not in the thesis (its drives had no computer-controlled enable): chosen free lines
  # DIO0 (pin 25) and DIO2 (pin 29) of port0, DGND pin 33. Active low, so that the lines'
  # power-up state (E Series: inputs pulled high) and a pulled connector both disable:
  # each line sinks the coil of a relay (or optocoupler) whose contact is in series with
  # the servo-on input of both drives.
  drive_enable: {line: Dev1/port0/line0, active_low: true, pin: 25,
                 note: "DIO0: servo drives 1 and 2 servo-on via relay (chosen, not in thesis)"}
  heartbeat: {line: Dev1/port0/line2, active_low: false, pin: 29,
              note: "DIO2: toggled every cycle; feeds an external retriggerable watchdog
                relay in series with the enables (chosen, not in thesis)"}
watchdog:
  # The NI 6025E (E Series) has no device watchdog timer (NI-DAQmx has it on X Series,
  # cDAQ-9185/9189 and industrial DIO boards); the hardware watchdog of this rig is the
  # external relay on the heartbeat line, which MUST be wired before arming. On a board
  # with a watchdog timer set device_timer: true (the enables then expire to disabled).
  device_timer: false
  timeout_s: 0.05
  heartbeat: heartbeat
