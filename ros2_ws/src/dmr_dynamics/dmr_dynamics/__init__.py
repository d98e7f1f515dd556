"""DMR dynamics model (M, V, B, A, J, reduced dynamics (9)), plant integrator, and the simulation nodes dmr_sim and vicon_sim."""
