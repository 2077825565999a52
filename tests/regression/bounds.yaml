# Localisation-error regression bounds; see testbed/regression.py.
# Recorded by `testbed regress --update`; edit scenarios by hand, then re-record.
tolerance: {relative: 0.25, absolute_m: 0.01}
scenarios:
  warehouse-tour:
    config: {world: warehouse, seed: 0}
    ape_rmse_m: 0.039
    ape_max_m: 0.13
  warehouse-tour-6m-lidar:
    config:
      world: warehouse
      seed: 0
      lidar: {max_range_m: 6.0}
    ape_rmse_m: 1.909
    ape_max_m: 5.258
  corridor-tour:
    config: {world: corridor, seed: 0}
    ape_rmse_m: 0.035
    ape_max_m: 0.122
  warehouse-perimeter-noisy-odometry:
    config:
      world: warehouse
      route: perimeter
      seed: 1
      odometry: {alpha1: 0.1, alpha2: 0.02, alpha3: 0.1, alpha4: 0.02}
    ape_rmse_m: 0.04
    ape_max_m: 0.154
