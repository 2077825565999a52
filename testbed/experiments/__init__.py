"""Experiments: the one experiment spec (``spec``), the runner of one closed-loop drive
(``runner``), its records and results folder (``records``, ``results``, ``metrics``), the
places of a world (``places``), plan queries (``plan_query``), the alignability-layer disk
cache (``alignability_layers``), the occlusion layer of a map of dynamics
(``dynamics_layers``), the social metrics (``social``) and what one process's runs share
(``cache``).

What is built on them lives beside: each study in :mod:`testbed.studies`, sweeps in
:mod:`testbed.sweeps`, bags in :mod:`testbed.io`. ``testbed.experiments.spec.ExperimentConfig``
is the spec's public path."""
