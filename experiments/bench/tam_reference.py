"""bench/tam.py's inputs (the bundle's graph and 512-d features) and its references: the TAM agent's loop in
plain NumPy and in PyTorch (one-thread processes, or threads in one), each step an env step and a minibatch
update, the same work as ours."""

from __future__ import annotations

from typing import Callable

import numpy as np

from aodjax.defaults import AVD_BUNDLE

BUNDLE = AVD_BUNDLE
FEATURE_DIM = 512
BATCH = 64
HIDDEN = 64


def bench_inputs():
    """(graph, features [N, 512] float32): see the module docstring."""
    from aodjax.synthetic_graphs import random_graph
    if (BUNDLE / "meta.json").is_file():
        from aodjax.bundle import load_avd_bundle
        bundle = load_avd_bundle(BUNDLE)
        graph, rgb = bundle.graph, np.asarray(bundle.features["rgb"], np.float32)
        if rgb.shape[1] == FEATURE_DIM:
            return graph, rgb, f"bundle {BUNDLE} ({bundle.backbone} features)"
        source = f"bundle {BUNDLE} graph, random {FEATURE_DIM}-d features"
    else:
        graph, source = random_graph(), f"random_graph(), random {FEATURE_DIM}-d features"
    features = np.random.default_rng(0).normal(size=(graph.num_views, FEATURE_DIM)).astype(np.float32)
    return graph, features, source


def reference_tables():
    import jax
    from aodjax.agents import dqn_data
    graph, features, _ = bench_inputs()
    data, _ = dqn_data.make_data(graph, {"rgb": features}, "rgb+box", graph.scan_names, graph.scan_names[:1],
                            normalisation="none")
    tables = jax.device_get({"next": data.env.next, "a_max": data.env.a_max, "end": data.env.end_view,
                             "box": data.env.box, "task_view": data.env.task_view,
                             "task_target": data.env.task_target})
    return {k: np.asarray(v) for k, v in tables.items()}, features


def reference_env_step(t, buf, slot: int, view: int, goal: int, action: int) -> tuple[int, bool]:
    """One TAM env step in plain Python (Eq. 8, end state, impossible move), written into buffer slot
    `slot`; shared by the NumPy and PyTorch reference loops."""
    after = int(t["next"][view, action])
    done = False
    if after < 0:
        after, reward = view, -1.0
    elif after == t["end"][view, goal]:
        reward, done = 1.0, True
    else:
        reward = 1.0 if action == t["a_max"][view, goal] else -1.0
    for key, value in (("view", view), ("target", goal), ("action", action), ("reward", reward),
                       ("next", after), ("done", float(done))):
        buf[key][slot] = value
    return after, done


def reference_loop(t, buf, capacity: int, rng, greedy: Callable, learn: Callable) -> Callable[[int], int]:
    """The agent loop both references share, as run(steps) -> steps, continuing from where the last call
    stopped: random actions for the first BATCH steps and with probability 0.1 after, else
    greedy(view, goal); one env step; learn(minibatch indices, N_s) once the memory holds BATCH
    transitions."""
    def reset():
        i = rng.integers(len(t["task_view"]))
        return int(t["task_view"][i]), int(t["task_target"][i]), 0

    state = {"episode": reset(), "n_s": 0}

    def run(num_steps: int) -> int:
        view, goal, steps = state["episode"]
        for n_s in range(state["n_s"] + 1, state["n_s"] + num_steps + 1):
            action = int(rng.integers(6)) if n_s <= BATCH or rng.random() < 0.1 else greedy(view, goal)
            view, done = reference_env_step(t, buf, (n_s - 1) % capacity, view, goal, action)
            steps += 1
            if done or steps >= 100:
                view, goal, steps = reset()
            if n_s > BATCH:
                learn(rng.integers(0, min(n_s, capacity), BATCH), n_s)
        state["episode"], state["n_s"] = (view, goal, steps), state["n_s"] + num_steps
        return num_steps
    return run


def numpy_reference(seed: int) -> Callable[[int], int]:
    t, features = reference_tables()
    rng = np.random.default_rng(seed)
    d = features.shape[1] + 4
    params = {"w1": rng.normal(size=(d, HIDDEN)) / np.sqrt(d), "b1": np.zeros(HIDDEN),
              "w2": rng.normal(size=(HIDDEN, 6)) / np.sqrt(HIDDEN), "b2": np.zeros(6)}
    params = {k: v.astype(np.float32) for k, v in params.items()}
    target = {k: v.copy() for k, v in params.items()}
    nu = {k: np.zeros_like(v) for k, v in params.items()}
    capacity, lr, gamma = 2000, 1e-3, 0.9
    buf = {"view": np.zeros(capacity, np.int64), "target": np.zeros(capacity, np.int64),
           "action": np.zeros(capacity, np.int64), "reward": np.zeros(capacity, np.float32),
           "next": np.zeros(capacity, np.int64), "done": np.zeros(capacity, np.float32)}

    def state_input(views, targets):
        return np.concatenate([features[views], t["box"][views, targets]], -1)

    def forward(p, x):
        h = np.maximum(x @ p["w1"] + p["b1"], 0)
        return h, h @ p["w2"] + p["b2"]

    def greedy(view, goal):
        return int(np.argmax(forward(params, state_input([view], [goal]))[1][0]))

    def learn(i, n_s):
        nonlocal target
        x = state_input(buf["view"][i], buf["target"][i])
        x_next = state_input(buf["next"][i], buf["target"][i])
        h, q = forward(params, x)
        _, q_next = forward(target, x_next)
        y = buf["reward"][i] + gamma * (1 - buf["done"][i]) * q_next.max(1)
        dq = np.zeros_like(q)
        dq[np.arange(BATCH), buf["action"][i]] = 2 * (q[np.arange(BATCH), buf["action"][i]] - y) / BATCH
        dh = (dq @ params["w2"].T) * (h > 0)
        grads = {"w2": h.T @ dq, "b2": dq.sum(0), "w1": x.T @ dh, "b1": dh.sum(0)}
        for k, g in grads.items():
            nu[k] = 0.9 * nu[k] + 0.1 * g * g
            params[k] -= lr * g / (np.sqrt(nu[k]) + 1e-8)
        if n_s % 2000 == 0:
            target = {k: v.copy() for k, v in params.items()}

    return reference_loop(t, buf, capacity, rng, greedy, learn)


def torch_reference(seed: int) -> Callable[[int], int]:
    import torch
    t, features = reference_tables()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    feats = torch.as_tensor(features)
    boxes = torch.from_numpy(t["box"].copy())      # device_get gives a read-only array
    net = torch.nn.Sequential(torch.nn.Linear(features.shape[1] + 4, HIDDEN), torch.nn.ReLU(),
                              torch.nn.Linear(HIDDEN, 6))
    target = torch.nn.Sequential(torch.nn.Linear(features.shape[1] + 4, HIDDEN), torch.nn.ReLU(),
                                 torch.nn.Linear(HIDDEN, 6))
    target.load_state_dict(net.state_dict())
    opt = torch.optim.RMSprop(net.parameters(), lr=1e-3, alpha=0.9)
    capacity = 2000
    buf = {k: torch.zeros(capacity, dtype=torch.long) for k in ("view", "target", "action", "next")}
    buf.update(reward=torch.zeros(capacity), done=torch.zeros(capacity))

    def greedy(view, goal):
        with torch.no_grad():
            return int(net(torch.cat([feats[view], boxes[view, goal]])[None]).argmax())

    def learn(i, n_s):
        i = torch.as_tensor(i)
        x = torch.cat([feats[buf["view"][i]], boxes[buf["view"][i], buf["target"][i]]], -1)
        x_next = torch.cat([feats[buf["next"][i]], boxes[buf["next"][i], buf["target"][i]]], -1)
        with torch.no_grad():
            y = buf["reward"][i] + 0.9 * (1 - buf["done"][i]) * target(x_next).max(1).values
        q = net(x).gather(1, buf["action"][i][:, None])[:, 0]
        loss = torch.mean((q - y) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if n_s % 2000 == 0:
            target.load_state_dict(net.state_dict())

    return reference_loop(t, buf, capacity, rng, greedy, learn)
