# Trial 3: a smooth curve through waypoints [t, x, y] (stands for the paper's third trajectory, Fig. 6).
name: trial3_waypoints
trajectory:
  type: waypoints
  points:
    - [0.0, 0.0, 0.0]
    - [10.0, 1.5, 0.4]
    - [20.0, 3.0, 0.2]
    - [30.0, 4.4, 0.7]
    - [40.0, 5.8, 0.5]
  polar_origin: [-2.0, 0.0]
case: parametric_uncertainty
controller: robust
estimator: particle_filter
duration: 40.0
seed: 3
transient: 10.0
initial_offset: {x: 0.05, y: 0.05, theta: 0.1}
