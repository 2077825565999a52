# Localisation-error regression bounds; see testbed/regression.py.
# Recorded by `testbed regress --update`; edit scenarios by hand, then re-record.
tolerance:
  relative: 0.25
  absolute_m: 0.01
scenarios:
  warehouse-tour:
    config:
      world: warehouse
      seed: 0
    ape_rmse_m: 0.038
    ape_max_m: 0.125
  warehouse-tour-6m-lidar:
    config:
      world: warehouse
      seed: 0
      lidar:
        max_range_m: 6.0
    ape_rmse_m: 0.496
    ape_max_m: 1.799
  corridor-tour:
    config:
      world: corridor
      seed: 0
    ape_rmse_m: 0.034
    ape_max_m: 0.111
  warehouse-perimeter-noisy-odometry:
    config:
      world: warehouse
      route: perimeter
      seed: 1
      odometry:
        alpha1: 0.1
        alpha2: 0.02
        alpha3: 0.1
        alpha4: 0.02
    ape_rmse_m: 0.039
    ape_max_m: 0.124
