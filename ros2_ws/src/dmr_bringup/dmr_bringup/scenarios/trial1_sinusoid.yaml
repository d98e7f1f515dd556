# Trial 1: a sinusoid along x (stands for the paper's first trajectory, Fig. 4).
name: trial1_sinusoid
trajectory:
  type: sinusoid
  speed: 0.15          # m/s along x
  amplitude: 0.3       # m
  frequency: 0.025     # Hz: one period over the 40 s run
  polar_origin: [-2.0, 0.0]
case: measurement_noise
controller: robust
estimator: particle_filter
duration: 40.0
seed: 1
transient: 10.0
initial_offset: {x: -0.05, y: 0.05, theta: 0.1}
