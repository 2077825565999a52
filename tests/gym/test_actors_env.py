"""The env among people: actors from the env config, the nearest person and zone in info."""

import numpy as np
from gymnasium.utils.env_checker import check_env
from helpers import box_world

from testbed.experiments.social import ZONE_NAMES, ZONES_M
from testbed.gym.env import NavigationEnv, info_fields

WAYS = [[[1.0, 3.3], [9.0, 3.3]], [[9.0, 4.8], [1.0, 4.8]]]


def _env(**changes):
    config = {
        "localisation": "ground_truth",
        "lidar": {"beams": 60, "backend": "grid"},
        "actors": {"people": 3, "paths": WAYS, "start_clearance_m": 0.5},
        **changes,
    }
    return NavigationEnv(box_world(), config=config)


def test_info_carries_the_nearest_person_and_its_zone():
    env = _env()
    _, info = env.reset(seed=1, options={"start": (1.0, 4.0, 0.0), "goal": (9.0, 4.0)})
    seen = []
    for _ in range(40):
        _, _, terminated, truncated, info = env.step(np.array([0.6, 0.0], np.float32))
        gap, zone = info["min_person_distance_m"], info["person_zone"]
        bands = [ZONES_M[n] for n in ZONE_NAMES[1:]][::-1]  # intimate, personal, social
        expected = next((3 - i for i, (_, hi) in enumerate(bands) if gap < hi), 0)
        assert zone == expected
        seen.append(gap)
        if terminated or truncated:
            break
    assert min(seen) < 3.6  # somebody came near
    assert set(info_fields(env.config, False)) >= {"min_person_distance_m", "person_zone"}
    env.close()


def test_the_env_with_actors_passes_gymnasiums_checker():
    env = _env(info="lean")
    check_env(env, skip_render_check=True)
    env.close()
