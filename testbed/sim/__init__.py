"""The simulated robot: a PyBullet world and lidar (``simulator``, ``bodies``) and the
odometry motion model it shares with the localiser (``motion``)."""
