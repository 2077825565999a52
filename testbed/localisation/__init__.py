"""Localisers: the protocol every localiser implements (``protocol``) and the registry that
builds one by name or import string (``registry``); Monte Carlo localisation with nav2
AMCL's parameters (``config``), split into its sensor model, resampling, clustering and the
filter (``mcl``); the ICP-EKF, point-to-line scan-to-map registration fused with odometry
in an extended Kalman filter (``icp_ekf``); and the CorAl scan monitor for online
introspection (``coral_monitor``)."""
