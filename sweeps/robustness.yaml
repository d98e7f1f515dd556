# Where does the robust term pay? Coulomb friction on the wheels (N m) against actuation delay
# (s), on the measurement-noise trial, robust against smc and pid, two seeds per cell.
#   ./dmr sweep sweeps/robustness.yaml --out sweeps/robustness
scenario: trial1_sinusoid
controllers: [robust, smc, pid]
seeds: 2
duration: 40
grid:
  plant.coulomb_friction: [0.0, 0.004, 0.008, 0.012]
  plant.actuation_delay: [0.0, 0.05, 0.1, 0.15]
