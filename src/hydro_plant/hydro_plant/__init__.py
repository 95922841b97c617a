"""hydro-servo physics: rig parameters (thesis Table 3-7), nonlinear pump and valve drive models, linear and reduced models, sensors, and the simulated plant node."""
