"""rejax's PPO, unchanged, on AVD-TAM-v0 (the synthetic bundle of `make precompute`): trained on the training
scans' tasks, then its success rate (end state reached within max_steps) and mean return against uniformly
random moves, on the training tasks and on the test scans' tasks, by rejax's own evaluate.

    .venv/bin/python examples/rejax_ppo_tam.py [--timesteps 200000] [--seed 0]

rejax (0.1.3) unpacks gymnax 0.x's five-value step; aodjax's envs follow gymnax 1.x's six values, so the
agent gets the env through LegacyStepAPI (gymnax's LegacyStepAPIWrapper, deep-copyable, docs/env.md).
"""

import argparse

import jax
import numpy as np
from rejax import PPO
from rejax.evaluate import evaluate

import aodjax
from aodjax.envs.gymnax_envs import LegacyStepAPI

parser = argparse.ArgumentParser()
parser.add_argument("--timesteps", type=int, default=200_000)
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--max-steps", type=int, default=50)
args = parser.parse_args()

env, params = aodjax.make("AVD-TAM-v0", split="train", max_steps=args.max_steps)
agent = PPO.create(env=LegacyStepAPI(env), env_params=params, total_timesteps=args.timesteps,
                   eval_freq=args.timesteps, num_envs=64, num_steps=64, num_epochs=4, num_minibatches=8,
                   learning_rate=1e-3)
train_state, _ = jax.jit(agent.train)(jax.random.key(args.seed))
policies = {"PPO": agent.make_act(train_state), "Random": lambda obs, key: jax.random.randint(key, (), 0, 6)}
for split in ("train", "test"):
    split_env, split_params = aodjax.make("AVD-TAM-v0", split=split, max_steps=args.max_steps)
    for name, act in policies.items():
        lengths, returns = evaluate(act, jax.random.key(1), LegacyStepAPI(split_env), split_params, 512,
                                    args.max_steps)
        success = np.mean(np.asarray(lengths) < args.max_steps)
        print(f"{split:5s} {name:6s}: success {success:.3f}, mean return {float(np.mean(returns)):+.2f} "
              f"(512 episodes of at most {args.max_steps} moves)")
