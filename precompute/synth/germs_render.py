"""Synthetic GERMS frames: give-and-take tracks rendered with pybullet's software renderer.

What is rendered (Malmir et al. 2015, Sec. 2): an object held in a gripper at the centre of view and
turned 180 degrees about the wrist axis (horizontal, in the image plane), the wrist pose of every frame
recorded in servo ticks (4096 a turn; wrist angle 0 at tick 1024). Two arms (the right gripper holds
the object from the image's right and turns it one way, the left from the left and the other way).
Training tracks: 6 fixed poses per object (3 grasp orientations x 2 arms, Sec. 2.3); validation and
test tracks: randomly perturbed grasps, object offsets, wrist start and lighting (the paper's
human-handed poses; 4 test tracks per object and arm where the paper has 2, for tighter intervals).
Behind the object a cluttered background of drifting shapes and texture patches changes from frame to
frame (the paper's TV screen showing classroom video).

Objects come in look-alike families of three (Fig. 3a: "not distinguishable from the rear view"): the
same mesh and colour, and on the front face a visor, two fins around a recessed plate. The plate is the
object's colour ("plain"), dark ("dark") or light ("light"). The fins hide the plate unless the front
faces the camera within about MARK_HALF_ANGLE_DEGREES, so the three tell apart only from a narrow
range of wrist poses; every grasp puts that range inside the 180-degree sweep (at the track's
`mark_tick`, recorded in tracks.json for diagnostics; the belief files do not carry it).

Layout of data/synthetic-germs/ (written by `render`):
    objects.json             [{"name", "label", "family", "member", "mesh", "colour"}], label = index
    tracks/<track>.npz       images uint8 [F, H, W, 3] RGB, poses int32 [F] wrist ticks (ascending),
                             boxes int32 [F, 4] object box (xmin, ymin, xmax, ymax) in pixels,
                             masks bool [F, H, W] object and gripper pixels (the rest is background)
    tracks.json              [{"track", "split", "arm", "object", "grasp", "frames", "file", "mark_tick"}]
    meta.json                seed, sizes, counts, timings (written last: a folder without it is incomplete)
precompute/synth/germs_build.py turns it into data/germs-beliefs/synthetic-germs/ (precompute_beliefs).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet_data
from tqdm import tqdm

from aodjax.envs.germs import ARMS, TICKS_PER_TURN
from aodjax.atomic import save_npz_atomic, write_json_atomic
from aodjax.germs_io import SPLITS
from precompute.synth.workers import exit_with_parent

MEMBERS = ("plain", "dark", "light")     # colour of the recessed plate: the object's own, dark, light
MARK_COLOURS = {"dark": (0.08, 0.08, 0.08), "light": (0.97, 0.97, 0.92)}
MARK_HALF_ANGLE_DEGREES = 30.0          # the visor's fins hide the plate beyond this angle from head-on
FAMILY_COLOURS = [(0.85, 0.25, 0.25), (0.25, 0.7, 0.3), (0.25, 0.4, 0.9), (0.9, 0.75, 0.2), (0.7, 0.3, 0.8),
                  (0.2, 0.75, 0.8), (0.95, 0.55, 0.2), (0.6, 0.6, 0.6), (0.55, 0.35, 0.2), (0.9, 0.5, 0.7)]
WRIST_ZERO_TICK = 1024                  # tick at which the wrist angle is 0
SWEEP_TICKS = TICKS_PER_TURN // 2       # 180 degrees (Sec. 2.3)
# Training grasps (Sec. 2.3, Fig. 4a), 3 orientations: (wrist angle at which the front faces the camera,
# yaw about the vertical). Test grasps draw the angle from MARK_ANGLE_RANGE: always inside the sweep.
TRAIN_GRASPS = ((math.pi / 4, math.pi / 8), (math.pi / 2, 0.0), (3 * math.pi / 4, -math.pi / 8))
MARK_ANGLE_RANGE = (math.pi / 6, 5 * math.pi / 6)
SPLIT_TRACKS_PER_ARM = {"train": len(TRAIN_GRASPS), "val": 1, "test": 4}   # the paper: each gripper twice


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
    """Every track's split, arm, object and grasp kind, numbered in a fixed order, with its mark tick."""
    plan = []
    for split in SPLITS:
        for obj in objects:
            for arm in ARMS:
                for k in range(SPLIT_TRACKS_PER_ARM[split]):
                    spec = {"track": len(plan), "split": split, "arm": arm, "object": obj["name"],
                            "grasp": f"fixed-{k}" if split == "train" else "perturbed"}
                    grasp = track_grasp(config, spec)
                    spec["mark_tick"] = WRIST_ZERO_TICK + round(grasp["mark_angle"] * TICKS_PER_TURN / (2 * math.pi))
                    plan.append(spec)
    return plan


def track_grasp(config: RenderConfig, spec: dict) -> dict:
    """How the object is held in one track: drawn per track from the seed, fixed grasps for training."""
    rng = np.random.default_rng([config.seed, 11, spec["track"]])
    if spec["grasp"] == "perturbed":
        grasp = {"mark_angle": rng.uniform(*MARK_ANGLE_RANGE), "yaw": rng.uniform(-math.pi / 6, math.pi / 6),
                 "tilt": rng.uniform(-math.pi / 12, math.pi / 12),
                 "offset": [rng.uniform(-0.03, 0.03), rng.uniform(-0.05, 0.05), rng.uniform(-0.03, 0.03)],
                 "start": WRIST_ZERO_TICK + int(rng.integers(-60, 61)),
                 "light": [rng.uniform(-1, 1), -1.0, rng.uniform(0.2, 1.5)]}
    else:
        mark_angle, yaw = TRAIN_GRASPS[int(spec["grasp"].split("-")[1])]
        grasp = {"mark_angle": mark_angle, "yaw": yaw, "tilt": 0.0, "offset": [0.0, 0.0, 0.0],
                 "start": WRIST_ZERO_TICK + int(rng.integers(-20, 21)), "light": [0.4, -1.0, 0.8]}
    grasp["rng"] = rng          # the track's pose spacing continues this stream
    return grasp


def background_rng(config: RenderConfig, spec: dict, obj: dict, copy: int = 0) -> np.random.Generator:
    """The background clip of a track (copy 0: as rendered; 1, 2, ...: training augmentation copies).
    Training tracks of one family, grasp and arm share their clips, so that in training the look-alikes
    differ only by their mark and a classifier cannot tell them apart by what is behind them; every
    other track gets its own clip."""
    if spec["split"] == "train":
        return np.random.default_rng([config.seed, 12, obj["family"], int(spec["grasp"].split("-")[1]),
                                      ARMS.index(spec["arm"]), copy])
    return np.random.default_rng([config.seed, 14, spec["track"]])


def background_textures() -> list[np.ndarray]:
    data = Path(pybullet_data.getDataPath())
    return [cv2.cvtColor(cv2.imread(str(data / name)), cv2.COLOR_BGR2RGB)
            for name in ("tex256.png", "checker_grid.jpg", "duckCM.png", "colors16.png")]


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
        self.textures = background_textures()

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
        """The object as one multibody (mesh plus the visor on its front, -y), built once per worker;
        (id, scale, half extents). The visor: a plate in the member's colour at the bottom of a short
        tube, its fins (+-z) deep enough to hide the plate beyond MARK_HALF_ANGLE_DEGREES of rotation about
        the wrist axis (x), its sides (+-x) closing it against sideways views, an object-coloured backing
        hiding it from behind."""
        if obj["name"] in self.bodies:
            return self.bodies[obj["name"]]
        pb = self.pb
        lo, hi = _mesh_bounds(self.data / obj["mesh"])
        scale = self.config.object_size / float((hi - lo).max())
        half = (hi - lo) * scale / 2
        mesh = self._visual(shapeType=pb.GEOM_MESH, fileName=str(self.data / obj["mesh"]), meshScale=[scale] * 3,
                            rgbaColor=[*obj["colour"], 1], visualFramePosition=list(-(lo + hi) / 2 * scale))
        plate_x, plate_z, thickness = float(np.clip(0.6 * half[0], 0.03, 0.06)), 0.03, 0.004
        depth = 2 * plate_z / math.tan(math.radians(MARK_HALF_ANGLE_DEGREES))
        front = -half[1]
        plate = self._visual(shapeType=pb.GEOM_BOX, halfExtents=[plate_x, thickness, plate_z],
                             rgbaColor=[*MARK_COLOURS.get(obj["member"], obj["colour"]), 1])
        fin = self._visual(shapeType=pb.GEOM_BOX, halfExtents=[plate_x + 2 * thickness, depth / 2, thickness],
                           rgbaColor=[*obj["colour"], 1])
        side = self._visual(shapeType=pb.GEOM_BOX, halfExtents=[thickness, depth / 2, plate_z],
                            rgbaColor=[*obj["colour"], 1])
        backing = self._visual(shapeType=pb.GEOM_BOX, halfExtents=[plate_x + 2 * thickness, thickness,
                                                                   plate_z + 2 * thickness],
                               rgbaColor=[*obj["colour"], 1])
        positions = [[0.0, front - thickness, 0.0], [0.0, front - depth / 2, plate_z + thickness],
                     [0.0, front - depth / 2, -plate_z - thickness], [plate_x + thickness, front - depth / 2, 0.0],
                     [-plate_x - thickness, front - depth / 2, 0.0], [0.0, front + thickness, 0.0]]
        n = len(positions)
        uid = pb.createMultiBody(
            baseMass=0, baseVisualShapeIndex=mesh, basePosition=[0, 0, -10], linkMasses=[0] * n,
            linkCollisionShapeIndices=[-1] * n, linkVisualShapeIndices=[plate, fin, fin, side, side, backing],
            linkPositions=positions, linkOrientations=[[0, 0, 0, 1]] * n, linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=[0] * n,
            linkJointTypes=[pb.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 0]] * n, physicsClientId=self.client)
        self.bodies[obj["name"]] = (uid, scale, half)
        return self.bodies[obj["name"]]

    def render_track(self, obj: dict, spec: dict) -> dict:
        """All frames of one track: images, wrist poses and object boxes."""
        pb, cfg = self.pb, self.config
        grasp = track_grasp(cfg, spec)
        rng = grasp["rng"]
        uid, _, half = self.body(obj)
        for other, _, _ in self.bodies.values():
            pb.resetBasePositionAndOrientation(other, [0, 0, -10], [0, 0, 0, 1], physicsClientId=self.client)
        side = 1.0 if spec["arm"] == "right" else -1.0          # gripper on the image's right or left
        # roll about the wrist axis such that the front faces the camera at wrist angle mark_angle
        roll, tilt, yaw = -side * grasp["mark_angle"], grasp["tilt"], grasp["yaw"]
        offset, start, light = np.asarray(grasp["offset"]), grasp["start"], grasp["light"]
        # poses: the sweep sampled unevenly (the servo speeds up and slows down), ascending, in ticks
        spacing = rng.uniform(0.6, 1.4, cfg.frames - 1)
        poses = start + np.round(np.concatenate([[0], np.cumsum(spacing) / spacing.sum()]) * SWEEP_TICKS)
        poses = np.clip(poses, 0, TICKS_PER_TURN - 1).astype(np.int32)
        hold = _rotation_matrix([roll, tilt, side * yaw])
        background = Background(background_rng(cfg, spec, obj), cfg.image_size, self.textures)
        images = np.zeros((cfg.frames, cfg.image_size, cfg.image_size, 3), np.uint8)
        masks = np.zeros((cfg.frames, cfg.image_size, cfg.image_size), bool)
        boxes = np.zeros((cfg.frames, 4), np.int32)
        grip_at = np.array([side * (half[0] + 0.07), 0, 0]) + offset
        for i, tick in enumerate(poses):
            angle = side * (tick - WRIST_ZERO_TICK) * 2 * math.pi / TICKS_PER_TURN
            wrist = _rotation_matrix([angle, 0, 0])              # about the wrist axis (image horizontal, x)
            pb.resetBasePositionAndOrientation(uid, list(offset), _quaternion(wrist @ hold),
                                               physicsClientId=self.client)
            grip = wrist @ _rotation_matrix([0, 0, 0 if side > 0 else math.pi])
            pb.resetBasePositionAndOrientation(self.gripper, list(grip_at), _quaternion(grip),
                                               physicsClientId=self.client)
            _, _, rgb, _, seg = pb.getCameraImage(cfg.image_size, cfg.image_size, self.view, self.projection,
                                                  renderer=pb.ER_TINY_RENDERER, lightDirection=light,
                                                  physicsClientId=self.client)
            rgb = np.asarray(rgb, np.uint8).reshape(cfg.image_size, cfg.image_size, 4)[..., :3]
            seg = np.asarray(seg).reshape(cfg.image_size, cfg.image_size)
            masks[i] = seg >= 0
            images[i] = np.where(masks[i][..., None], rgb, background.frame(i))
            ys, xs = np.nonzero(seg == uid)
            boxes[i] = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) if len(xs) else (0, 0, cfg.image_size, cfg.image_size)
        return {"images": images, "poses": poses, "boxes": boxes, "masks": masks}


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
        # mid-range colours: no shape looks like a dark or light plate
        self.shapes = [(rng.integers(3), rng.uniform(60, 200, 3), rng.uniform(0, size, 2), rng.uniform(-1.5, 1.5, 2),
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
    save_npz_atomic(out_file, **track)
    return spec["track"]


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the render workers), user + system."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def render(out: str | os.PathLike = "data/synthetic-germs", config: RenderConfig = RenderConfig(),
           workers: int = 2) -> Path:
    """Render every track into `out` (layout in the module docstring); deterministic per config.seed."""
    out = Path(out)
    (out / "meta.json").unlink(missing_ok=True)
    shutil.rmtree(out / "tracks", ignore_errors=True)   # a killed render's tracks are discarded, never reused
    (out / "tracks").mkdir(parents=True, exist_ok=True)
    start, cpu_start = time.perf_counter(), cpu_seconds()
    objects = object_catalog(config)
    plan = track_plan(config, objects)
    by_name = {o["name"]: o for o in objects}
    for spec in plan:
        spec["frames"], spec["file"] = config.frames, f"tracks/{spec['track']:05d}.npz"
    jobs = [(config, by_name[s["object"]], s, out / s["file"]) for s in plan]
    # ProcessPoolExecutor, not multiprocessing.Pool: a worker that dies (killed, out of memory) raises here
    # instead of leaving its tracks waiting for ever. Leaving the block joins the workers, so their CPU
    # time counts in cpu_seconds().
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=exit_with_parent,
                             initargs=(os.getpid(),)) as pool:
        try:
            for _ in tqdm(pool.map(_render_one, jobs, chunksize=4), total=len(jobs),
                          desc="render synthetic GERMS", unit="track"):
                pass
        except BrokenProcessPool:
            raise ChildProcessError("synthetic GERMS: a rendering process died (killed, or out of memory?)") from None
    write_json_atomic(out / "objects.json", objects)
    write_json_atomic(out / "tracks.json", plan)
    write_json_atomic(out / "meta.json", {"format": "synthetic-germs", "version": 2, "config": asdict(config),
                                          "objects": len(objects), "tracks": len(plan),
                                          "frames": len(plan) * config.frames,
                                          "render_seconds": round(time.perf_counter() - start, 1),
                                          "render_cpu_seconds": round(cpu_seconds() - cpu_start, 1)})
    return out
