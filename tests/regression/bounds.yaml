# Localisation-error regression bounds; see testbed/experiments/regression.py.
# Recorded by `testbed regress --update [--localiser NAME] [--workers N]`;
# edit scenarios by hand, then re-record.
seeds: 5
failure_m: 1.0
tolerance: {relative: 0.25, absolute_m: 0.01, failure_rate: 0.2}
scenarios:
  warehouse-tour:
    config: {world: warehouse, seed: 0}
  warehouse-tour-6m-lidar:
    config:
      world: warehouse
      seed: 0
      lidar: {max_range_m: 6.0}
  corridor-tour:
    config: {world: corridor, seed: 0}
  warehouse-perimeter-noisy-odometry:
    config:
      world: warehouse
      route: perimeter
      seed: 1
      odometry: {alpha1: 0.1, alpha2: 0.02, alpha3: 0.1, alpha4: 0.02}
