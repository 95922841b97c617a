"""hydro-servo control: pole-placement state feedback design, pump and valve control laws, reference signals, the controller and reference nodes."""
