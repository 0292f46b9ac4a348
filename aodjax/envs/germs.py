"""GERMS active recognition environment (Malmir et al. 2015, Sec. 3; docs/decisions.md D2): pure, jit/vmap.

A TrackSet holds the tracks of one arm and split as padded arrays: per track the frames sorted by wrist
pose, each frame's belief over the objects, the track's label and arm. The state is the naive-Bayes fused
belief of the frames seen so far (Eq. 1), kept in log space; an action rotates the wrist by one of ten
offsets and the next frame is the frame of the same track whose pose is nearest to the new wrist pose.

Two choices the paper leaves open on a recorded data set (EnvConfig; the paper's reading is the default):
- fusion: Alg. 1 line 14 fuses the frame every move reaches. On the robot every move takes a new image;
  in a recording a move into a range end (clamp) or back to a pose already seen returns the *same*
  frame, and fusing it again counts one observation many times ("every_move", the paper as written and
  the public code). "new_frames" fuses each distinct frame once: Eq. 1 over the distinct observations.
- observation: the policy network's input. The paper: the fused belief B_t alone (Sec. 3). "belief_and_pose"
  adds where the wrist is in the track's range (0 at the low end, 1 at the high end), which the robot
  reads from its encoder (Sec. 2.5); without it a belief-only policy cannot tell a range end from the middle.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

# Wrist encoder: 4096 ticks a turn (12-bit Dynamixel encoder, Sec. 2.5), so pi = 2048 ticks.
TICKS_PER_TURN = 4096
# The ten rotations of Sec. 3.2 in the public code's index order: 0..4 = -pi/64 .. -pi/4, 5..9 = +pi/64 .. +pi/4.
ACTION_TICKS = np.array([-32, -64, -128, -256, -512, 32, 64, 128, 256, 512], np.int32)
NUM_ACTIONS = len(ACTION_TICKS)
ARMS = ("left", "right")
# Pose of padding frames: farther from any wrist target (-4096 .. 8192) than every real pose (0 .. 4095).
PAD_POSE = 1 << 20
LOG_FLOOR = np.log(1e-30)   # log of a zero belief entry, so that one frame cannot veto a class for ever


@dataclasses.dataclass(frozen=True)
class TrackSet:
    """Tracks of one split as numpy arrays; frames of each track sorted by wrist pose, padded to F."""
    beliefs: np.ndarray       # float32 [T, F, C]: per-frame belief (rows sum to 1; padding rows 0)
    poses: np.ndarray         # int32 [T, F]: wrist pose in ticks, ascending; padding = PAD_POSE
    lengths: np.ndarray       # int32 [T]: number of real frames of each track
    labels: np.ndarray        # int32 [T]: object label (index into class_names)
    arms: np.ndarray          # int8 [T]: index into ARMS
    track_ids: np.ndarray     # int64 [T]: the file's track id t
    rows: np.ndarray          # int64 [T, F]: row of each frame in the source arrays, -1 = padding
    class_names: tuple[str, ...]  # [C]: object name of each label

    @property
    def num_tracks(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def num_classes(self) -> int:
        return int(self.beliefs.shape[2])

    @property
    def num_frames(self) -> int:
        return int(self.lengths.sum())

    def frames(self) -> tuple[np.ndarray, np.ndarray]:
        """(track, frame) index of every real frame, track-major."""
        track = np.repeat(np.arange(self.num_tracks, dtype=np.int32), self.lengths)
        frame = np.concatenate([np.arange(n, dtype=np.int32) for n in self.lengths])
        return track, frame


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    range_rule: str = "clamp"   # "clamp" (the paper's wrist range) | "wrap" (the public code's DataLoader rule)
    reward: str = "paper"       # "paper": +-10 on the fused prediction | "margin": +10 x (top1 - top2) if right
    fusion: str = "every_move"  # "every_move" (Alg. 1 as written) | "new_frames": a frame already fused adds nothing
    observation: str = "belief"  # "belief" (Sec. 3.1: B_t) | "belief_and_pose": B_t and the wrist's place in its range


@struct.dataclass
class EnvParams:
    log_beliefs: jax.Array    # float32 [T, F, C]: log of each frame's belief (floored at LOG_FLOOR)
    poses: jax.Array          # int32 [T, F]
    pose_min: jax.Array       # int32 [T]: lowest and highest pose of each track (the range ends)
    pose_max: jax.Array       # int32 [T]
    labels: jax.Array         # int32 [T]
    start_track: jax.Array    # int32 [M]: every real frame is a start state
    start_frame: jax.Array    # int32 [M]
    max_steps: jax.Array      # int32 []: truncation (Fig. 7 tests 30 moves)

    @property
    def max_steps_in_episode(self) -> jax.Array:   # gymnax's name (agents written for gymnax read it)
        return self.max_steps


@struct.dataclass
class EnvState:
    track: jax.Array          # int32
    frame: jax.Array          # int32: index into the track's frames
    log_belief: jax.Array     # float32 [C]: log P(O | I_1..I_n), normalised
    fused: jax.Array          # bool [F]: frames of the track fused so far
    steps: jax.Array          # int32: moves taken


def make_env_params(tracks: TrackSet, max_steps: int = 30) -> EnvParams:
    last = tracks.lengths - 1
    start_track, start_frame = tracks.frames()
    log_beliefs = np.maximum(np.log(np.maximum(tracks.beliefs, 1e-38)), LOG_FLOOR).astype(np.float32)
    return EnvParams(
        log_beliefs=jnp.asarray(log_beliefs), poses=jnp.asarray(tracks.poses, jnp.int32),
        pose_min=jnp.asarray(tracks.poses[:, 0], jnp.int32),
        pose_max=jnp.asarray(tracks.poses[np.arange(tracks.num_tracks), last], jnp.int32),
        labels=jnp.asarray(tracks.labels, jnp.int32),
        start_track=jnp.asarray(start_track), start_frame=jnp.asarray(start_frame),
        max_steps=jnp.asarray(max_steps, jnp.int32))


# ------------------------------------------------------------------------------------------ belief
def normalise_log(log_belief: jax.Array) -> jax.Array:
    return log_belief - jax.nn.logsumexp(log_belief, axis=-1, keepdims=True)


def fuse(log_belief: jax.Array, log_frame_belief: jax.Array) -> jax.Array:
    """Eq. 1, naive Bayes: P(O | I_1..I_n) proportional to prod_i P(O | I_i), in log space."""
    return normalise_log(log_belief + log_frame_belief)


def observe(state: EnvState, params: EnvParams, config: EnvConfig) -> jax.Array:
    """The network's input: the accumulated belief B_t (probabilities), and with "belief_and_pose" the
    pose of the current frame scaled to 0..1 over the track's range."""
    belief = jnp.exp(state.log_belief)
    if config.observation == "belief":
        return belief
    if config.observation == "belief_and_pose":
        t = state.track
        span = jnp.maximum(params.pose_max[t] - params.pose_min[t], 1)
        place = (params.poses[t, state.frame] - params.pose_min[t]) / span
        return jnp.concatenate([belief, place[None].astype(belief.dtype)])
    raise ValueError(f"observation must be 'belief' or 'belief_and_pose', not {config.observation!r}")


def observation_size(params: EnvParams, config: EnvConfig) -> int:
    return params.log_beliefs.shape[-1] + (config.observation == "belief_and_pose")


def fuse_frame(state: EnvState, frame, params: EnvParams, config: EnvConfig) -> tuple[jax.Array, jax.Array]:
    """(log belief, fused mask) after looking at `frame`; with "new_frames" a frame already fused adds nothing."""
    log_belief = fuse(state.log_belief, params.log_beliefs[state.track, frame])
    if config.fusion == "new_frames":
        log_belief = jnp.where(state.fused[frame], state.log_belief, log_belief)
    elif config.fusion != "every_move":
        raise ValueError(f"fusion must be 'every_move' or 'new_frames', not {config.fusion!r}")
    return log_belief, state.fused.at[frame].set(True)


# ------------------------------------------------------------------------------------------ wrist
def target_pose(pose, offset, pose_min, pose_max, rule: str):
    """Wrist pose after a rotation by `offset` ticks, with the range ends handled by `rule`."""
    p = pose + offset
    if rule == "clamp":
        return jnp.clip(p, pose_min, pose_max)
    if rule == "wrap":
        # DataLoader.get_data_for_pose of the public code, its three cases as written (docs/decisions.md D2.4).
        return jnp.where(p > pose_max, p - pose_max,
               jnp.where((p > 0) & (p < pose_min), pose_max - p,
               jnp.where(p < 0, pose_max - (pose_min - p), p)))
    raise ValueError(f"range_rule must be 'clamp' or 'wrap', not {rule!r}")


def nearest_frame(poses: jax.Array, target) -> jax.Array:
    """Frame of the track whose pose is nearest to target (first of ties), for a target of any shape;
    padding poses never win."""
    target = jnp.asarray(target)
    return jnp.argmin(jnp.abs(poses - target[..., None]), axis=-1).astype(jnp.int32)


def correct_and_margin(log_belief: jax.Array, label) -> tuple[jax.Array, jax.Array]:
    belief = jnp.exp(log_belief)
    top2 = jax.lax.top_k(belief, 2)[0]
    return jnp.argmax(log_belief) == label, top2[0] - top2[1]


def reward_of(log_belief: jax.Array, label, kind: str) -> jax.Array:
    """Sec. 3.2: +-10 on whether argmax of the fused belief is the label; 'margin': the public code's +10 x margin."""
    correct, margin = correct_and_margin(log_belief, label)
    if kind == "paper":
        return jnp.where(correct, 10.0, -10.0)
    if kind == "margin":
        return jnp.where(correct, 10.0 * margin, -10.0)
    raise ValueError(f"reward must be 'paper' or 'margin', not {kind!r}")


# ------------------------------------------------------------------------------------------ gymnax API
def reset_to(key: jax.Array, params: EnvParams, config: EnvConfig, track, frame) -> tuple[jax.Array, EnvState]:
    """Start from a given frame: the state is that frame's belief alone (Alg. 1 lines 6-9)."""
    del key  # the start is given and the observation exact
    fused = jnp.zeros(params.poses.shape[1], bool).at[frame].set(True)
    state = EnvState(track=jnp.asarray(track, jnp.int32), frame=jnp.asarray(frame, jnp.int32),
                     log_belief=normalise_log(params.log_beliefs[track, frame]), fused=fused, steps=jnp.int32(0))
    return observe(state, params, config), state


def reset(key: jax.Array, params: EnvParams, config: EnvConfig) -> tuple[jax.Array, EnvState]:
    """A start frame drawn uniformly from all frames of the set (Alg. 1 line 4)."""
    i = jax.random.randint(key, (), 0, params.start_track.shape[0])
    return reset_to(key, params, config, params.start_track[i], params.start_frame[i])


def next_frame(state: EnvState, action, params: EnvParams, config: EnvConfig) -> jax.Array:
    """Alg. 1 line 12, Next-Image: the frame nearest to the wrist pose after rotating by ACTION_TICKS[action]
    (an action or an array of them: the track's poses are gathered once)."""
    t = state.track
    poses = params.poses[t]
    pose = target_pose(poses[state.frame], jnp.asarray(ACTION_TICKS)[action],
                       params.pose_min[t], params.pose_max[t], config.range_rule)
    return nearest_frame(poses, pose)


def moves_to_new_frames(state: EnvState, params: EnvParams, config: EnvConfig) -> jax.Array:
    """bool [NUM_ACTIONS]: which rotations reach a frame not fused yet (the robot knows the poses it has seen)."""
    return ~state.fused[next_frame(state, jnp.arange(NUM_ACTIONS), params, config)]


def step(key: jax.Array, state: EnvState, action, params: EnvParams, config: EnvConfig):
    """Rotate the wrist by ACTION_TICKS[action], look at the nearest frame, fuse its belief (Alg. 1 lines 12-14)."""
    del key  # the transition is deterministic
    t = state.track
    frame = next_frame(state, action, params, config)
    log_belief, fused = fuse_frame(state, frame, params, config)
    new_state = EnvState(track=t, frame=frame, log_belief=log_belief, fused=fused, steps=state.steps + 1)
    reward = reward_of(log_belief, params.labels[t], config.reward)
    correct, _ = correct_and_margin(log_belief, params.labels[t])
    truncated = new_state.steps >= params.max_steps
    return observe(new_state, params, config), new_state, reward, jnp.bool_(False), truncated, {"correct": correct}


def auto_reset(key: jax.Array, state: EnvState, action, params: EnvParams, config: EnvConfig):
    """step, then (as gymnax) a start frame from reset(key) where the episode ended (truncated: GERMS has no
    end state); the observation before the reset is info["final_obs"]."""
    final_obs, next_state, reward, terminated, truncated, info = step(key, state, action, params, config)
    done = terminated | truncated
    reset_obs, reset_state = reset(key, params, config)
    state = jax.tree.map(lambda fresh, old: jnp.where(done, fresh, old), reset_state, next_state)
    obs = jnp.where(done, reset_obs, final_obs)
    return obs, state, reward, terminated, truncated, {**info, "final_obs": final_obs}


# ------------------------------------------------------------------------------------------ evaluation
class Episodes(NamedTuple):
    """Test plays (policy_episodes: one from every frame), leaves [S, ...]; entry 0 of a step axis is the
    start frame alone."""
    frames: jax.Array         # int32 [S, steps + 1]: the frame looked at after each move
    actions: jax.Array        # int32 [S, steps]: the rotation (index into ACTION_TICKS) of each move
    log_belief: jax.Array     # float32 [S, steps + 1, C]: the fused belief after each move
    correct: jax.Array        # bool [S, steps + 1]: argmax of the fused belief is the track's label
    distinct: jax.Array       # int32 [S, steps + 1]: distinct frames seen


def policy_episodes(key: jax.Array, params: EnvParams, config: EnvConfig, steps: int,
                    select_action: Callable[[jax.Array, EnvState], jax.Array]) -> Episodes:
    """Sec. 4's test: `steps` moves of select_action(key, state) -> action from every frame as a start
    state, start s drawing from split(key, S)[s]."""

    def rollout(key, track, frame):
        _, state = reset_to(key, params, config, track, frame)

        def move(state, key):
            k_act, k_step = jax.random.split(key)
            action = select_action(k_act, state)
            _, state, _, _, _, info = step(k_step, state, action, params, config)
            return state, (state.frame, action, state.log_belief, info["correct"], state.fused.sum(dtype=jnp.int32))

        first = jnp.argmax(state.log_belief) == params.labels[track]
        _, (frames, actions, beliefs, correct, distinct) = jax.lax.scan(move, state, jax.random.split(key, steps))
        return Episodes(jnp.concatenate([state.frame[None], frames]), actions,
                        jnp.concatenate([state.log_belief[None], beliefs]), jnp.concatenate([first[None], correct]),
                        jnp.concatenate([jnp.ones(1, jnp.int32), distinct]))

    keys = jax.random.split(key, params.start_track.shape[0])
    return jax.vmap(rollout)(keys, params.start_track, params.start_frame)


def episode_accuracy(episodes: Episodes) -> dict[str, jax.Array]:
    """{"accuracy": float32 [steps + 1] over the start frames (entry 0: the first frame alone),
    "distinct_frames": float32 [steps + 1], the mean number of distinct frames seen}."""
    return {"accuracy": episodes.correct.mean(axis=0, dtype=jnp.float32),
            "distinct_frames": episodes.distinct.mean(axis=0, dtype=jnp.float32)}


def evaluate_policy(key: jax.Array, params: EnvParams, config: EnvConfig, steps: int,
                    select_action: Callable[[jax.Array, EnvState], jax.Array]) -> dict[str, jax.Array]:
    """Sec. 4: accuracy of argmax of the fused belief after 0..steps moves, every frame a start state
    (policy_episodes, episode_accuracy)."""
    return episode_accuracy(policy_episodes(key, params, config, steps, select_action))
