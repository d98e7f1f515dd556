# Trial 2: a lane change (stands for the paper's second trajectory, Fig. 5).
name: trial2_lane_change
trajectory:
  type: lane_change
  speed: 0.15
  offset: 0.5          # m to the left
  time: 15.0           # s, centre of the manoeuvre
  width: 3.0           # s
  polar_origin: [-2.0, 0.0]
case: unmodeled_dynamics
controller: robust
estimator: particle_filter
duration: 40.0
seed: 2
transient: 10.0
initial_offset: {x: -0.05, y: -0.05, theta: -0.1}
