"""The closed loop: simulator, localisation, control, metrics, experiments, gym env, CLI.

Importing the package registers the Gymnasium environments (string entry points, so
neither PyBullet nor the environment module is imported until one is made)::

    import gymnasium
    import testbed  # noqa: F401  (registers the ids)

    env = gymnasium.make("testbed/Warehouse-v0", render_mode="rgb_array")
    env = gymnasium.make("testbed/World-v0", world="corridor:corridors=3", localisation="mcl")
"""

from gymnasium.envs.registration import register, registry

# Simulated time limit of an episode: 1000 steps of 0.1 s, long enough to cross the
# warehouse's diagonal (about 53 m) at half speed.
MAX_EPISODE_STEPS = 1000

ENV_IDS = {
    "testbed/Warehouse-v0": {"world": "warehouse"},
    "testbed/Corridor-v0": {"world": "corridor"},
    "testbed/World-v0": {},
}

for _env_id, _kwargs in ENV_IDS.items():
    if _env_id not in registry:
        register(
            id=_env_id,
            entry_point="testbed.gym.env:NavigationEnv",
            vector_entry_point="testbed.gym.vector:NavigationVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=_kwargs,
        )
