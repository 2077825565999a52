# How much risk weight? planner.weight (lambda: the risk-aware objective is
# length + lambda * integral of cost ds) against localisation error and path length,
# on both shipped worlds with a short (6 m) and a long (12 m) lidar, 3 seeds each.
#   testbed sweep sweeps/risk-weight.yaml --workers 2
#   testbed report results/experiments.db --sweep risk-weight
# Pairs 0 and 1 of each world (warehouse: aisles 1 and 2; corridor: corridors 1 and 2)
# keep it to 144 distinct runs (48 s on 2 idle cores); drop `pairs` for
# every pair (9 and 4).
name: risk-weight
base:
  pairs: [0, 1]
  seeds: 3
grid:
  world: [warehouse, corridor]
  lidar.max_range_m: [6, 12]
  planner.weight: [0, 0.5, 1, 2, 4, 8]
