"""The gymnasium adapter: a plain loop over GymEnv (one env) and GymVectorEnv (16 envs) of AVD-TAM-v0 with
random moves, NumPy observations in and out, as a PyTorch agent would drive it.

    .venv/bin/python examples/gymnasium_loop.py
"""

import numpy as np

from aodjax.gym import GymEnv, GymVectorEnv

env = GymEnv("AVD-TAM-v0", split="train", max_steps=50)
obs, info = env.reset(seed=0)
episode_return, episodes, returns = 0.0, 0, []
while episodes < 5:
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    episode_return += reward
    if terminated or truncated:
        returns.append(episode_return)
        episode_return, episodes = 0.0, episodes + 1
        obs, info = env.reset()
print(f"GymEnv: observation {obs.shape} {obs.dtype}, returns of 5 episodes {returns}")

envs = GymVectorEnv("AVD-TAM-v0", num_envs=16, split="train", max_steps=50)
obs, info = envs.reset(seed=0)
ended = 0
for _ in range(200):
    obs, rewards, terminated, truncated, info = envs.step(envs.action_space.sample())
    ended += int(np.sum(terminated | truncated))     # ended envs restart in the same step (info["final_obs"])
print(f"GymVectorEnv: observations {obs.shape}, {ended} episodes ended in 200 steps of 16 envs")
