"""Path following on the pose estimate: the pure-pursuit follower (``pure_pursuit``)."""
