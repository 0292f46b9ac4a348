"""Draw episodes of a policy of your own through the env library (docs/env.md): AVD-TAM-v0's test tasks and
GERMS-v0's test frames, a uniformly random policy standing in for yours; writes episodes/*.png.

    .venv/bin/python examples/draw_episodes.py
"""

import jax

import aodjax
from aodjax.bundle import load_avd_bundle
from aodjax.defaults import AVD_BUNDLE, GERMS_BELIEFS
from aodjax.envs import germs
from aodjax.evaluation import run_tasks
from aodjax.germs_io import read_germs
from experiments.episode_plots import avd_rollouts, draw_avd, draw_germs, germs_rollouts

# AVD: run_tasks runs the policy from given tasks as the project's evaluation does (the episode frozen once
# it ends), avd_rollouts reads the episodes, draw_avd draws one (the map, the views along the path).
bundle = load_avd_bundle(AVD_BUNDLE)
env, params = aodjax.make("AVD-TAM-v0", bundle=bundle, split="test")
start, target = params.env.task_view[:3], params.env.task_target[:3]      # three test tasks


@jax.jit
def my_episodes(key, params):
    def act(carry, key, obs, t):
        observation = env.observe_obs(obs, params)       # what env.step gives the policy  # noqa: F841
        return carry, jax.random.randint(key, (), 0, env.num_actions), ()     # your policy's move here
    return run_tasks(act, key, params.env, env.config, start, target, 50)


rollouts = avd_rollouts(bundle, my_episodes(jax.random.key(0), params), params.env, start, target,
                        method="my policy")
for m in range(3):
    print(draw_avd(rollouts, m, f"episodes/mine-{m}.png"))

# GERMS: germs.policy_episodes plays from every test frame; draw_germs draws one play's fused belief.
env, params = aodjax.make("GERMS-v0", arm="left", split="test")


@jax.jit
def my_plays(key, params):
    def select_action(key, state):
        belief = germs.observe(state, params, env.config)      # the observation  # noqa: F841
        return jax.random.randint(key, (), 0, env.num_actions)  # your policy's rotation here
    return germs.policy_episodes(key, params, env.config, 30, select_action)


tracks = read_germs(GERMS_BELIEFS, "left", splits=("test",))["test"]
plays = germs_rollouts(tracks, params, my_plays(jax.random.key(0), params), config="GERMS-v0",
                       method="my policy", seed=0, arm="left")
print(draw_germs(plays, 0, "episodes/mine-germs-0.png"))
