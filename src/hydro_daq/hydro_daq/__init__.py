"""hydro-servo bridge to the real rig: NI-DAQmx and simulated backends, calibration, channel maps (thesis Appendix D), watchdog, limits and arming."""
