"""Experiments: the one experiment spec (``spec``), the runner of one closed-loop drive
(``runner``), its records and results folder (``records``, ``results``, ``metrics``), and the
jobs built on them: the comparison of shortest and risk-aware paths (``compare``,
``compare_stats``), the alignability-vs-error study, the localisation regression, the
alignability-layer cache, the CorAl evaluation, the map-quality benchmark and plan queries.
Pipelines that load data, simulate and write files live here, not in ``quality``."""
