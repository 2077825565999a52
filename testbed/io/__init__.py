"""Robot data in and out: rosbag2 recording and replay (``bags``) and the ROS messages they
hold (``bag_messages``), CARMEN laser logs (``carmen``), the replay of either (``replay``,
``any_data``), its scan-to-map agreement (``agreement``), the SLAM benchmark's relations
(``relations``), tf frames (``frames``) and people's trajectory files (``trajectories``)."""
