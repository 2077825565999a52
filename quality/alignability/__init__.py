"""Alignability: per-pose metrics of how well a scan constrains the pose (``metrics``:
Nobili's surface normals, the Cramér-Rao bound), D2D-NDT and its covariance (``ndt``,
``ndt_kernels``), the metrics as layers over a grid's free cells (``layers``), their nav2
parameters (``nav2``), sampling a layer at points (``sampling``) and ramps from a layer to
a planner cost (``cost_ramps``)."""
