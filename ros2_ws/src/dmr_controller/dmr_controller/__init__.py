"""Reference trajectories, the SMC + robust saturation controller, baseline controllers, and the trajectory_planner and controller nodes."""
