"""Studies: one module, one question, each a pipeline from a spec to a results folder.

``compare`` (shortest against risk-aware paths, closed loop, and ``risk_dynamics`` with a
map of dynamics; ``compare_stats`` its paired statistics), ``crowd`` (MCL among people),
``dynamics_map`` (maps of dynamics from trajectory files and logged actors),
``dynamics_study`` (planning around the crowd with such a map), ``alignability`` (does low
alignability precede localisation error?), ``monitor`` (the introspection monitor's scores
along a study's runs), ``mitigation`` (what acting on the monitor buys), ``regression``
(localisation error against stored bounds), ``coral`` (CorAl's accuracy against
misalignment), ``log_maps`` (occupancy grids built from laser logs, clean and with mapping
defects) and ``map_quality`` (the map-quality benchmark). ``records`` holds the rows and
runs that studies produce and figures draw."""
