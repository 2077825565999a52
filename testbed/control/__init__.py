"""Control on the pose estimate and the live scan: the pure-pursuit follower
(``pure_pursuit``), local avoidance (``local_costmap``, ``local_controller``), recovery
behaviours (``recoveries``) and mitigation policies (``mitigation``)."""
