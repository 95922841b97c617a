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
