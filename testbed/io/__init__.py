"""Robot data in and out: rosbag2 recording and replay (``bags``) and the ROS messages they
hold (``bag_messages``)."""
