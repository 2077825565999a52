"""Localisers: Monte Carlo localisation with nav2 AMCL's parameters (``config``), split into
its sensor model, resampling, clustering and the filter (``mcl``), and the CorAl scan
monitor for online introspection (``coral_monitor``)."""
