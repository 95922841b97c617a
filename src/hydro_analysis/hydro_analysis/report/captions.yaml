# Title, caption and corresponding thesis figures (pump drive, valve drive) of each run
# figure, keyed by its file name without ".png" (hydro_analysis.report.figures).
step_response:
  title: Step response
  thesis: {pump: 5-9/5-10, valve: 5-11/5-12}
  caption: >-
    Reference (black), measured (blue), filtered (red) and linear-model (magenta,
    (4.24)/(4.45) driven by the reference) position; below, one rising edge with the
    63.2 % level, the design time constant T = 1/(2πf) and the measured one.
position:
  title: Position response
  thesis: {pump: 5-17/5-18, valve: "5-28"}
  caption: >-
    Reference, measured, filtered and linear-model position over the whole chirp, and
    detail views at low and high frequency (truth in green in simulation).
filter_error:
  title: Filter error
  thesis: {pump: "5-19", valve: "5-29"}
  caption: >-
    Error between the measured and the filtered position (4.5.5.1), with detail views; in
    simulation also the filter's error against the truth.
pressures:
  title: Chamber pressures
  thesis: {pump: "5-20", valve: "5-30"}
  caption: >-
    Measured (blue), filtered (red) and true (green, simulation) chamber pressures.
load_pressure:
  title: Load pressure
  thesis: {pump: "5-22", valve: "5-31"}
  caption: >-
    Load pressure γ p_A − p_B (3.21): measured, filtered, linear model (dynamic part plus
    the static m g / A_B) and truth.
bode:
  title: Closed-loop Bode diagram
  thesis: {pump: 5-23/5-24, valve: "5-32"}
  caption: >-
    Magnitude and phase of measured position over reference: FFT ratio of Appendix C
    (blue dots) and averaged H1 estimate (orange) with its coherence, against the closed
    loop (4.24)/(4.45) (red).
openloop_signal:
  title: Open-loop test signal and position
  thesis: {pump: 5-14/5-16, valve: "5-25"}
  caption: >-
    The drive voltage of the open-loop sweep and the cylinder position it produces.
openloop_bode:
  title: Open-loop Bode diagram
  thesis: {pump: "5-15", valve: 5-26/5-27}
  caption: >-
    Measured position per drive voltage (FFT ratio over the sweep band, H1 estimate)
    against the model up to its resonance.
  valve_caption: >-
    Measured position per drive voltage (FFT ratio over the sweep band, H1 estimate)
    against the model up to its resonance, with the extension and retraction
    linearisations.
identified:
  title: Identified parameters
  caption: >-
    Each parameter's estimate of the augmented unscented Kalman filter with its ±2σ
    band, the value it started from and, in simulation, the truth — a step where the
    simulated rig changed during the run (beyond the thesis: its 6.3).
friction_signal:
  title: Friction test signal
  thesis: "5-5"
  caption: >-
    The slow chirp reference (blue) and the filtered position (red).
friction_scatter:
  title: Friction force vs velocity
  thesis: "5-6"
  caption: >-
    Friction force of (5.7) from the measured chamber pressures (averaged every 10
    samples) against the estimated velocity, and the bin means (red).
friction_binned:
  title: Mean friction force vs velocity
  thesis: "5-7"
  caption: >-
    Mean friction of the 40 velocity bins, the straight-line fit of the bins above the
    threshold (shaded) that gives b, and — in simulation — the same from the true
    pressures and the rig's parameter.
friction_inertia:
  title: Body force due to acceleration
  thesis: "5-8"
  caption: >-
    m ẍ from the derivative of the estimated velocity (Savitzky-Golay).
leakage_pressures:
  title: Steady-state chamber pressures
  thesis: "5-3"
  caption: >-
    Measured chamber pressures of each operating point and the settled means the
    identification uses.
leakage_position:
  title: Cylinder position at rest
  thesis: "5-4"
  caption: >-
    Measured position during the hold runs (closed loop, constant reference), smoothed,
    relative to the reference: the cylinder wanders by micrometres while the pump speeds
    are averaged (the thesis' open-loop point moved 2 mm in 33 s).
leakage_speeds:
  title: Offset speeds and the identified leakage model
  caption: >-
    The total pump speeds that hold the cylinder at rest at each pressure sum, and the
    offset speeds (3.32)/(3.36) that the identified coefficients predict (5.1.1).
compare_step:
  title: Step response, both drives
  caption: >-
    Measured position of the pump and the valve drive for the same square-wave reference
    and design (Tables 5-1/5-3, Figures 5-9/5-11); right, a rising edge with the linear
    model.
compare_bode:
  title: Bode diagram, both drives
  caption: >-
    Closed-loop magnitude and phase of both drives from the same chirp and design
    (Tables 5-5/5-6; Figures 5-23/5-24 and 5-32).
compare_energy:
  title: Energy, both drives
  caption: >-
    Net pump energy (motoring counted negative) against the valve drive's supply input
    with its relief and metering losses, the useful energy and the efficiencies, next to
    the theoretical maximum of a constant-pressure valve circuit, 38.5 % (2.10).
