# Localisation-error regression bounds; see testbed/studies/regression.py.
# Recorded by `testbed regress --update [--localiser NAME] [--workers N]`;
# edit scenarios by hand, then re-record.
seeds: 5
failure_m: 1.0
tolerance: {relative: 0.25, absolute_m: 0.01, failure_rate: 0.2}
scenarios:
  warehouse-tour:
    config: {world: warehouse, seed: 0}
    recorded:
      mcl:
        ape_rmse_m: {median: 0.039, p90: 0.039, worst: 0.039}
        ape_max_m: {median: 0.142, p90: 0.16, worst: 0.169}
        failure_rate: 0.0
      icp_ekf:
        ape_rmse_m: {median: 0.018, p90: 0.019, worst: 0.019}
        ape_max_m: {median: 0.085, p90: 0.098, worst: 0.104}
        failure_rate: 0.0
  warehouse-tour-6m-lidar:
    config:
      world: warehouse
      seed: 0
      lidar: {max_range_m: 6.0}
    recorded:
      mcl:
        ape_rmse_m: {median: 3.653, p90: 12.619, worst: 18.433}
        ape_max_m: {median: 7.593, p90: 25.316, worst: 34.306}
        failure_rate: 1.0
      icp_ekf:
        ape_rmse_m: {median: 0.097, p90: 0.106, worst: 0.108}
        ape_max_m: {median: 0.382, p90: 0.397, worst: 0.402}
        failure_rate: 0.0
  corridor-tour:
    config: {world: corridor, seed: 0}
    recorded:
      mcl:
        ape_rmse_m: {median: 0.037, p90: 0.039, worst: 0.04}
        ape_max_m: {median: 0.126, p90: 0.142, worst: 0.145}
        failure_rate: 0.0
      icp_ekf:
        ape_rmse_m: {median: 0.018, p90: 0.019, worst: 0.019}
        ape_max_m: {median: 0.073, p90: 0.09, worst: 0.091}
        failure_rate: 0.0
  corridor-tour-6m-lidar:
    config:
      world: corridor
      seed: 0
      lidar: {max_range_m: 6.0}
    recorded:
      mcl:
        ape_rmse_m: {median: 0.149, p90: 0.163, worst: 0.165}
        ape_max_m: {median: 0.559, p90: 0.622, worst: 0.634}
        failure_rate: 0.0
      icp_ekf:
        ape_rmse_m: {median: 0.039, p90: 0.053, worst: 0.057}
        ape_max_m: {median: 0.18, p90: 0.219, worst: 0.223}
        failure_rate: 0.0
  warehouse-perimeter-noisy-odometry:
    config:
      world: warehouse
      route: perimeter
      seed: 1
      odometry: {alpha1: 0.1, alpha2: 0.02, alpha3: 0.1, alpha4: 0.02}
    recorded:
      mcl:
        ape_rmse_m: {median: 0.04, p90: 0.041, worst: 0.041}
        ape_max_m: {median: 0.154, p90: 0.186, worst: 0.197}
        failure_rate: 0.0
      icp_ekf:
        ape_rmse_m: {median: 0.025, p90: 0.027, worst: 0.027}
        ape_max_m: {median: 0.116, p90: 0.158, worst: 0.17}
        failure_rate: 0.0
  aces-raw-log:
    config: {seed: 0}
    replay: {data: ../../../shared/data/laser/raw/aces.clf.bz2, map: ../../../shared/data/laser/aces-corrected.log.gz,
      relations: ../../../shared/data/laser/raw/aces.relations}
    recorded:
      mcl:
        relations_trans_m: {median: 0.059, p90: 0.059, worst: 0.059}
        relations_rot_deg: {median: 0.794, p90: 0.796, worst: 0.797}
        failure_rate: 0.0
      icp_ekf:
        relations_trans_m: {median: 0.054, p90: 0.054, worst: 0.054}
        relations_rot_deg: {median: 0.795, p90: 0.795, worst: 0.795}
        failure_rate: 0.0
