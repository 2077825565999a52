"""Agents for the navigation env behind one interface (:class:`~testbed.gym.agents.base.Agent`):
random, scripted path followers (shortest and risk-aware OMPL paths tracked by pure
pursuit), PPO and cost-constrained PPO (Stable-Baselines3, the ``rl`` extra), with their
training and their evaluation on a task's held-out episodes."""
