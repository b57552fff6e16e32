"""Vehicle-level control loops (PID, the quadrotor cascade of Fig. 2.10)."""
