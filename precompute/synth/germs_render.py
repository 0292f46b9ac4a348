"""Synthetic GERMS: give-and-take tracks rendered with pybullet's software renderer, then beliefs.

What is rendered (Malmir et al. 2015, Sec. 2): an object held in a gripper at the centre of view and
turned 180 degrees about the wrist axis (horizontal, in the image plane), the wrist pose of every frame
recorded in servo ticks (4096 a turn; wrist angle 0 at tick 1024). Two arms (the right gripper holds
the object from the image's right and turns it one way, the left from the left and the other way).
Training tracks: 6 fixed poses per object (3 grasp orientations x 2 arms, Sec. 2.3); validation and
test tracks: randomly perturbed grasps, object offsets, scales, wrist start and lighting (the paper's
human-handed poses). Behind the object a cluttered background of drifting shapes and texture patches
changes from frame to frame (the paper's TV screen showing classroom video).

Objects come in look-alike families of three: the same mesh and colour, "plain", "spot" (a mark on the
front face) and "back" (a differently coloured back plate). From the sides all three look the same;
the front tells "spot" from the others, the back tells "back" from the others, so which views an agent
chooses matters.

Layout of data/synthetic-germs/ (written by `render`):
    objects.json             [{"name", "label", "family", "member", "mesh", "colour"}], label = index
    tracks/<track>.npz       images uint8 [F, H, W, 3] RGB, poses int32 [F] wrist ticks (ascending),
                             boxes int32 [F, 4] object box (xmin, ymin, xmax, ymax) in pixels
    tracks.json              [{"track", "split", "arm", "object", "grasp", "frames", "file"}]
    meta.json                seed, sizes, counts, timings (written last: a folder without it is incomplete)
`precompute_beliefs` turns it into data/germs-beliefs/synthetic-germs/{train,val,test}-{left,right}.pickle
in the public format (precompute/germs_io.py): frozen AlexNet fc7 features of the box crop, a softmax
classifier trained on the training tracks only, its temperature fitted on the validation tracks.

    python -m precompute.synth.germs_render [--out data] [--seed 0] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet_data
from tqdm import tqdm

from aodjax.envs.germs import ARMS, TICKS_PER_TURN
from aodjax.graph import write_json_atomic
from precompute.germs_io import SPLITS, pickle_name, write_germs_pickle

MEMBERS = ("plain", "spot", "back")
FAMILY_COLOURS = [(0.85, 0.25, 0.25), (0.25, 0.7, 0.3), (0.25, 0.4, 0.9), (0.9, 0.75, 0.2), (0.7, 0.3, 0.8),
                  (0.2, 0.75, 0.8), (0.95, 0.55, 0.2), (0.6, 0.6, 0.6), (0.55, 0.35, 0.2), (0.9, 0.5, 0.7)]
WRIST_ZERO_TICK = 1024                  # tick at which the wrist angle is 0
SWEEP_TICKS = TICKS_PER_TURN // 2       # 180 degrees (Sec. 2.3)
# Training grasps (Sec. 2.3, Fig. 4a): (roll about the wrist axis, yaw about the vertical) per orientation.
TRAIN_GRASPS = ((0.0, 0.0), (math.pi / 3, math.pi / 6), (-math.pi / 3, -math.pi / 6))
SPLIT_TRACKS_PER_ARM = {"train": len(TRAIN_GRASPS), "val": 1, "test": 2}   # test: each gripper twice (Sec. 2.3)


@dataclass(frozen=True)
class RenderConfig:
    seed: int = 0
    families: int = 8
    frames: int = 48                    # frames per track over the 180-degree sweep
    image_size: int = 128
    crop_size: int = 96                 # box crop fed to AlexNet
    object_size: float = 0.3            # metres, longest side
    camera_distance: float = 0.75
    fov: float = 40.0


# ------------------------------------------------------------------------------------------ objects
def _mesh_bounds(path: Path) -> tuple[np.ndarray, np.ndarray]:
    vertices = [line.split()[1:4] for line in path.read_text(errors="ignore").splitlines() if line.startswith("v ")]
    v = np.asarray(vertices, np.float64)
    return v.min(0), v.max(0)


def object_catalog(config: RenderConfig) -> list[dict]:
    """Families of three look-alike objects; family f uses one of pybullet_data's random meshes."""
    rng = np.random.default_rng([config.seed, 7])
    meshes = rng.choice(1000, config.families, replace=False)
    objects = []
    for f, mesh_index in enumerate(meshes):
        mesh = f"random_urdfs/{mesh_index:03d}/{mesh_index:03d}.obj"
        colour = FAMILY_COLOURS[f % len(FAMILY_COLOURS)]
        for m, member in enumerate(MEMBERS):
            objects.append({"name": f"germ{f:02d}-{member}", "label": len(objects), "family": f, "member": member,
                            "mesh": mesh, "colour": colour})
    return objects


def track_plan(config: RenderConfig, objects: list[dict]) -> list[dict]:
    """Every track's split, arm, object and grasp kind, numbered in a fixed order."""
    plan = []
    for split in SPLITS:
        for obj in objects:
            for arm in ARMS:
                for k in range(SPLIT_TRACKS_PER_ARM[split]):
                    plan.append({"track": len(plan), "split": split, "arm": arm, "object": obj["name"],
                                 "grasp": f"fixed-{k}" if split == "train" else "perturbed"})
    return plan


class Scene:
    """One pybullet DIRECT connection per worker process: the held object, its marks and the gripper."""

    def __init__(self, config: RenderConfig):
        import pybullet as pb
        self.pb, self.config = pb, config
        self.client = pb.connect(pb.DIRECT)
        self.data = Path(pybullet_data.getDataPath())
        self.bodies: dict[str, tuple[int, float, np.ndarray]] = {}
        self.gripper = self._gripper()
        self.view = pb.computeViewMatrix([0, -config.camera_distance, 0], [0, 0, 0], [0, 0, 1],
                                         physicsClientId=self.client)
        self.projection = pb.computeProjectionMatrixFOV(config.fov, 1.0, 0.05, 5.0, physicsClientId=self.client)
        self.textures = [cv2.cvtColor(cv2.imread(str(self.data / name)), cv2.COLOR_BGR2RGB)
                         for name in ("tex256.png", "checker_grid.jpg", "duckCM.png", "colors16.png")]

    def _visual(self, **kw) -> int:
        return self.pb.createVisualShape(physicsClientId=self.client, **kw)

    def _gripper(self) -> int:
        pb = self.pb
        forearm = self._visual(shapeType=pb.GEOM_CYLINDER, radius=0.03, length=0.16, rgbaColor=[0.35, 0.35, 0.38, 1],
                               visualFrameOrientation=pb.getQuaternionFromEuler([0, math.pi / 2, 0]))
        finger = self._visual(shapeType=pb.GEOM_BOX, halfExtents=[0.03, 0.008, 0.045], rgbaColor=[0.2, 0.2, 0.22, 1])
        return pb.createMultiBody(
            baseMass=0, baseVisualShapeIndex=forearm, linkMasses=[0, 0], linkCollisionShapeIndices=[-1, -1],
            linkVisualShapeIndices=[finger, finger], linkPositions=[[-0.09, 0.035, 0], [-0.09, -0.035, 0]],
            linkOrientations=[[0, 0, 0, 1]] * 2, linkInertialFramePositions=[[0, 0, 0]] * 2,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2, linkParentIndices=[0, 0],
            linkJointTypes=[pb.JOINT_FIXED] * 2, linkJointAxis=[[0, 0, 0]] * 2, physicsClientId=self.client)

    def body(self, obj: dict) -> tuple[int, float, np.ndarray]:
        """The object as one multibody (mesh plus its member's mark), built once per worker; (id, scale, half extents)."""
        if obj["name"] in self.bodies:
            return self.bodies[obj["name"]]
        pb = self.pb
        lo, hi = _mesh_bounds(self.data / obj["mesh"])
        scale = self.config.object_size / float((hi - lo).max())
        half = (hi - lo) * scale / 2
        mesh = self._visual(shapeType=pb.GEOM_MESH, fileName=str(self.data / obj["mesh"]), meshScale=[scale] * 3,
                            rgbaColor=[*obj["colour"], 1], visualFramePosition=list(-(lo + hi) / 2 * scale))
        links = {}
        if obj["member"] == "spot":      # a mark on the front face (+y of the object)
            shape = self._visual(shapeType=pb.GEOM_SPHERE, radius=0.3 * min(half[0], half[2]) + 0.01,
                                 rgbaColor=[0.05, 0.05, 0.05, 1])
            links = {"shape": shape, "position": [0.0, -half[1] * 0.9, half[2] * 0.2]}
        if obj["member"] == "back":      # a differently coloured back plate (-y of the object)
            shape = self._visual(shapeType=pb.GEOM_BOX, halfExtents=[half[0] * 0.75, 0.01, half[2] * 0.75],
                                 rgbaColor=[0.97, 0.97, 0.95, 1])
            links = {"shape": shape, "position": [0.0, half[1] * 0.95, 0.0]}
        kwargs = {}
        if links:
            kwargs = dict(linkMasses=[0], linkCollisionShapeIndices=[-1], linkVisualShapeIndices=[links["shape"]],
                          linkPositions=[links["position"]], linkOrientations=[[0, 0, 0, 1]],
                          linkInertialFramePositions=[[0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
                          linkParentIndices=[0], linkJointTypes=[pb.JOINT_FIXED], linkJointAxis=[[0, 0, 0]])
        uid = pb.createMultiBody(baseMass=0, baseVisualShapeIndex=mesh, basePosition=[0, 0, -10],
                                 physicsClientId=self.client, **kwargs)
        self.bodies[obj["name"]] = (uid, scale, half)
        return self.bodies[obj["name"]]

    def render_track(self, obj: dict, spec: dict) -> dict:
        """All frames of one track: images, wrist poses and object boxes."""
        pb, cfg = self.pb, self.config
        rng = np.random.default_rng([cfg.seed, 11, spec["track"]])
        uid, _, half = self.body(obj)
        for other, _, _ in self.bodies.values():
            pb.resetBasePositionAndOrientation(other, [0, 0, -10], [0, 0, 0, 1], physicsClientId=self.client)
        side = 1.0 if spec["arm"] == "right" else -1.0          # gripper on the image's right or left
        if spec["grasp"] == "perturbed":
            roll, yaw = rng.uniform(-math.pi / 2, math.pi / 2), rng.uniform(-math.pi / 4, math.pi / 4)
            tilt = rng.uniform(-math.pi / 8, math.pi / 8)
            offset = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.05, 0.05), rng.uniform(-0.03, 0.03)])
            start = WRIST_ZERO_TICK + int(rng.integers(-120, 121))
            light = [rng.uniform(-1, 1), -1.0, rng.uniform(0.2, 1.5)]
        else:
            roll, yaw = TRAIN_GRASPS[int(spec["grasp"].split("-")[1])]
            tilt, offset = 0.0, np.zeros(3)
            start = WRIST_ZERO_TICK + int(rng.integers(-20, 21))
            light = [0.4, -1.0, 0.8]
        # poses: the sweep sampled unevenly (the servo speeds up and slows down), ascending, in ticks
        spacing = rng.uniform(0.6, 1.4, cfg.frames - 1)
        poses = start + np.round(np.concatenate([[0], np.cumsum(spacing) / spacing.sum()]) * SWEEP_TICKS)
        poses = np.clip(poses, 0, TICKS_PER_TURN - 1).astype(np.int32)
        grasp = _rotation_matrix([roll, tilt, side * yaw])
        background = Background(rng, cfg.image_size, self.textures)
        images = np.zeros((cfg.frames, cfg.image_size, cfg.image_size, 3), np.uint8)
        boxes = np.zeros((cfg.frames, 4), np.int32)
        grip_at = np.array([side * (half[0] + 0.07), 0, 0]) + offset
        for i, tick in enumerate(poses):
            angle = side * (tick - WRIST_ZERO_TICK) * 2 * math.pi / TICKS_PER_TURN
            wrist = _rotation_matrix([angle, 0, 0])              # about the wrist axis (image horizontal, x)
            pb.resetBasePositionAndOrientation(uid, list(offset), _quaternion(wrist @ grasp),
                                               physicsClientId=self.client)
            grip = wrist @ _rotation_matrix([0, 0, 0 if side > 0 else math.pi])
            pb.resetBasePositionAndOrientation(self.gripper, list(grip_at), _quaternion(grip),
                                               physicsClientId=self.client)
            _, _, rgb, _, seg = pb.getCameraImage(cfg.image_size, cfg.image_size, self.view, self.projection,
                                                  renderer=pb.ER_TINY_RENDERER, lightDirection=light,
                                                  physicsClientId=self.client)
            rgb = np.asarray(rgb, np.uint8).reshape(cfg.image_size, cfg.image_size, 4)[..., :3]
            seg = np.asarray(seg).reshape(cfg.image_size, cfg.image_size)
            images[i] = np.where((seg >= 0)[..., None], rgb, background.frame(i))
            ys, xs = np.nonzero(seg == uid)
            boxes[i] = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) if len(xs) else (0, 0, cfg.image_size, cfg.image_size)
        return {"images": images, "poses": poses, "boxes": boxes}


def _rotation_matrix(euler) -> np.ndarray:
    rx, ry, rz = euler
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return z @ y @ x


def _quaternion(m: np.ndarray) -> list[float]:
    """Rotation matrix -> (x, y, z, w)."""
    w = math.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return [x, y, z, w]


class Background:
    """A cluttered scene behind the object that changes every frame: drifting shapes and texture patches."""

    def __init__(self, rng: np.random.Generator, size: int, textures: list[np.ndarray]):
        self.size = size
        self.base = rng.uniform(40, 200, 3)
        self.shapes = [(rng.integers(3), rng.uniform(0, 255, 3), rng.uniform(0, size, 2), rng.uniform(-1.5, 1.5, 2),
                        rng.uniform(5, 20)) for _ in range(10)]
        self.patches = []
        for _ in range(3):
            tex = textures[rng.integers(len(textures))]
            side = int(rng.integers(16, 40))
            y, x = rng.integers(0, tex.shape[0] - side), rng.integers(0, tex.shape[1] - side)
            self.patches.append((tex[y:y + side, x:x + side], rng.uniform(0, size, 2), rng.uniform(-1, 1, 2)))

    def frame(self, i: int) -> np.ndarray:
        n = self.size
        image = np.empty((n, n, 3), np.uint8)
        image[:] = np.clip(self.base + np.linspace(-30, 30, n)[:, None, None], 0, 255).astype(np.uint8)
        for patch, at, velocity in self.patches:
            x, y = ((at + velocity * i) % (n + patch.shape[0]) - patch.shape[0]).astype(int)
            x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + patch.shape[1], n), min(y + patch.shape[0], n)
            if x1 > x0 and y1 > y0:
                image[y0:y1, x0:x1] = patch[y0 - y:y1 - y, x0 - x:x1 - x]
        for kind, colour, at, velocity, radius in self.shapes:
            cx, cy = ((at + velocity * i) % n).astype(int)
            r, c = int(radius), tuple(float(v) for v in colour)
            if kind == 0:
                cv2.circle(image, (cx, cy), r, c, -1)
            elif kind == 1:
                cv2.rectangle(image, (cx - r, cy - r // 2), (cx + r, cy + r // 2), c, -1)
            else:
                cv2.line(image, (cx - r, cy - r), (cx + r, cy + r), c, 3)
        return image


# ------------------------------------------------------------------------------------------ render
_WORKER: dict = {}


def _render_one(args) -> int:
    config, obj, spec, out_file = args
    if "scene" not in _WORKER:
        _WORKER["scene"] = Scene(config)
    track = _WORKER["scene"].render_track(obj, spec)
    tmp = out_file.with_name(f".{out_file.stem}.tmp{os.getpid()}.npz")
    np.savez(tmp, **track)
    os.replace(tmp, out_file)
    return spec["track"]


def render(out: str | os.PathLike = "data/synthetic-germs", config: RenderConfig = RenderConfig(),
           workers: int = 2) -> Path:
    """Render every track into `out` (layout in the module docstring); deterministic per config.seed."""
    out = Path(out)
    (out / "tracks").mkdir(parents=True, exist_ok=True)
    (out / "meta.json").unlink(missing_ok=True)
    start = time.perf_counter()
    objects = object_catalog(config)
    plan = track_plan(config, objects)
    by_name = {o["name"]: o for o in objects}
    for spec in plan:
        spec["frames"], spec["file"] = config.frames, f"tracks/{spec['track']:05d}.npz"
    jobs = [(config, by_name[s["object"]], s, out / s["file"]) for s in plan]
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        for _ in tqdm(pool.imap_unordered(_render_one, jobs, chunksize=4), total=len(jobs),
                      desc="render synthetic GERMS", unit="track"):
            pass
    write_json_atomic(out / "objects.json", objects)
    write_json_atomic(out / "tracks.json", plan)
    write_json_atomic(out / "meta.json", {"format": "synthetic-germs", "version": 1, "config": asdict(config),
                                          "objects": len(objects), "tracks": len(plan),
                                          "frames": len(plan) * config.frames,
                                          "render_seconds": round(time.perf_counter() - start, 1)})
    return out


# ------------------------------------------------------------------------------------------ beliefs
def box_crops(images: np.ndarray, boxes: np.ndarray, size: int, margin: float = 0.1) -> np.ndarray:
    """Square crops around each box (enlarged by `margin`), resized to size x size, float32 in [0, 1]."""
    n, height, width, _ = images.shape
    crops = np.empty((n, size, size, 3), np.float32)
    for i, (x0, y0, x1, y1) in enumerate(boxes):
        cx, cy, half = (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0) * (1 + margin) / 2
        a0, b0 = int(max(0, cx - half)), int(max(0, cy - half))
        a1, b1 = int(min(width, math.ceil(cx + half))), int(min(height, math.ceil(cy + half)))
        crops[i] = cv2.resize(images[i, b0:b1, a0:a1], (size, size), interpolation=cv2.INTER_AREA) / 255.0
    return crops


def train_softmax(features: np.ndarray, labels: np.ndarray, num_classes: int, steps: int = 300,
                  l2: float = 1e-3, seed: int = 0):
    """Softmax regression on standardised features (the softmax layer of Fig. 6), full-batch Adam."""
    import jax
    import jax.numpy as jnp
    import optax

    mean, std = features.mean(0), features.std(0) + 1e-6
    x = jnp.asarray((features - mean) / std)
    y = jnp.asarray(labels)
    params = {"w": 0.01 * jax.random.normal(jax.random.key(seed), (x.shape[1], num_classes)),
              "b": jnp.zeros(num_classes)}
    optimiser = optax.adam(1e-2)

    def loss(p):
        logits = x @ p["w"] + p["b"]
        return optax.softmax_cross_entropy_with_integer_labels(logits, y).mean() + l2 * jnp.sum(p["w"] ** 2)

    @jax.jit
    def fit(params):
        def update(carry, _):
            p, opt = carry
            g = jax.grad(loss)(p)
            u, opt = optimiser.update(g, opt, p)
            return (optax.apply_updates(p, u), opt), None
        return jax.lax.scan(update, (params, optimiser.init(params)), None, length=steps)[0][0]

    params = jax.device_get(fit(params))
    return lambda f: ((f - mean) / std) @ params["w"] + params["b"]


def fit_temperature(logits: np.ndarray, labels: np.ndarray) -> float:
    """The temperature that minimises the validation negative log-likelihood (grid search)."""
    def nll(t):
        z = logits / t
        z = z - z.max(1, keepdims=True)
        return float(-(z[np.arange(len(labels)), labels] - np.log(np.exp(z).sum(1))).mean())
    grid = np.exp(np.linspace(np.log(0.05), np.log(50), 200))
    return float(grid[np.argmin([nll(t) for t in grid])])


def softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(1, keepdims=True)
    e = np.exp(z)
    return (e / e.sum(1, keepdims=True)).astype(np.float32)


def precompute_beliefs(frames_root: str | os.PathLike = "data/synthetic-germs",
                       out: str | os.PathLike = "data/germs-beliefs/synthetic-germs",
                       weights: str | None = None, batch: int = 256) -> Path:
    """Beliefs of every rendered frame in the public pickle format (module docstring)."""
    from precompute.backbones import load_backbone

    frames_root, out = Path(frames_root), Path(out)
    meta = json.loads((frames_root / "meta.json").read_text())
    config = RenderConfig(**meta["config"])
    objects = json.loads((frames_root / "objects.json").read_text())
    plan = json.loads((frames_root / "tracks.json").read_text())
    label_of = {o["name"]: o["label"] for o in objects}
    start = time.perf_counter()
    backbone = load_backbone("alexnet", weights=weights, seed=config.seed)
    features, poses, track_of = [], [], []
    pending: list[np.ndarray] = []

    def flush():
        features.append(backbone.embed(np.concatenate(pending)))
        pending.clear()

    for spec in tqdm(plan, desc="AlexNet features of box crops", unit="track"):
        with np.load(frames_root / spec["file"]) as track:
            pending.append(box_crops(track["images"], track["boxes"], config.crop_size))
            poses.append(track["poses"])
        track_of.append(np.full(len(poses[-1]), spec["track"]))
        if sum(len(p) for p in pending) >= batch:
            flush()
    if pending:
        flush()
    features = np.concatenate(features).astype(np.float32)
    poses, track_of = np.concatenate(poses), np.concatenate(track_of)
    split_of = np.array([s["split"] for s in plan])[track_of]
    arm_of = np.array([s["arm"] for s in plan])[track_of]
    labels = np.array([label_of[s["object"]] for s in plan])[track_of]

    train = split_of == "train"
    classify = train_softmax(features[train], labels[train], len(objects), seed=config.seed)
    logits = classify(features)
    val = split_of == "val"
    temperature = fit_temperature(logits[val], labels[val])
    beliefs = softmax(logits / temperature)
    obj2label = {o["name"]: o["label"] for o in objects}
    accuracy = {}
    for split in SPLITS:
        for arm in ARMS:
            rows = (split_of == split) & (arm_of == arm)
            write_germs_pickle(out / pickle_name(split, arm), beliefs[rows], poses[rows], labels[rows],
                               track_of[rows], obj2label)
            accuracy[f"{split}-{arm}"] = round(float((beliefs[rows].argmax(1) == labels[rows]).mean()), 4)
    write_json_atomic(out / "meta.json", {
        "format": "germs-beliefs", "source": str(frames_root), "synthetic": True,
        "backbone": {"name": "alexnet", "weights": backbone.weights_label, "feature": "fc7", "crop": config.crop_size},
        "classifier": "softmax regression on the train split, temperature fitted on val",
        "temperature": temperature, "single_frame_accuracy": accuracy,
        "belief_seconds": round(time.perf_counter() - start, 1)})
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="data", help="data folder (synthetic-germs/ and germs-beliefs/ inside)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--weights", default=None, help="torchvision AlexNet weights (default: seeded init)")
    args = parser.parse_args(argv)
    frames = render(Path(args.out) / "synthetic-germs", RenderConfig(seed=args.seed), workers=args.workers)
    print(precompute_beliefs(frames, Path(args.out) / "germs-beliefs" / "synthetic-germs", weights=args.weights))


if __name__ == "__main__":
    main()
