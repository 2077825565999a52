# The best point of sweeps/risk-weight.yaml by search instead of the whole grid: the same
# worlds, lidar ranges and pairs, the risk weight anywhere in [0, 8], 8 trials of Optuna's
# TPE sampler (4 at random first). The objective prices length against error: mean APE
# rmse of the risk-aware runs (m) plus 0.1 m per unit of path-length overhead over the
# shortest paths (a path 10 % longer costs as much as 1 cm more error).
#   testbed sweep sweeps/risk-weight-search.yaml --workers 2
#   testbed report results/experiments.db --sweep risk-weight-search
# At most 8 x 6 risk-aware runs and 4 x 6 shortest ones: 72 runs, half the grid's 144.
name: risk-weight-search
base:
  pairs: [0, 1]
  seeds: 3
search:
  fields:
    world: {choices: [warehouse, corridor]}
    lidar.max_range_m: {choices: [6, 12]}
    planner.weight: {low: 0, high: 8}
  objective:
    metric: ape_rmse_m
    planner: risk_aware
    direction: minimize
    length_price: 0.1
  trials: 8
  seed: 0
  startup_trials: 4
