"""The Gymnasium environment: its config (the experiment spec plus the episode's), cost
layers, spawn sampling, the env over the one closed loop, wrappers, rollouts, rendering."""
