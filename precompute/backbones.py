"""Frozen ImageNet backbones in Flax with torchvision's layouts: ResNet-18, ResNet-50, AlexNet.

Every Flax module is named after the torchvision module it mirrors ("layer1_0" is `layer1.0`,
"features_3" is `features.3`), so a torchvision state dict maps onto the Flax variables by name alone:
conv weights OIHW -> HWIO, linear weights (out, in) -> (in, out), BatchNorm weight/bias/running_mean/
running_var -> scale/bias/mean/var. Inference only: BatchNorm applies its running statistics.

Without a weights file the networks get a seeded initialisation ("seeded-init"): He-normal conv and
linear weights, zero biases (drawn with NumPy), then every BatchNorm's running statistics calibrated on
one seeded noise batch, so that activations stay O(1) through the residual stages (uncalibrated, they
grow with every block, and the float16 feature files must hold them).

    backbone = load_backbone("resnet18", weights="resnet18.safetensors")
    backbone.embed(images)      # [B, H, W, 3] in [0, 1] -> [B, 512]
    backbone.spatial(images)    # -> [B, H/8, W/8, 128]
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from functools import partial
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import traverse_util
from jax.sharding import AxisType, NamedSharding, PartitionSpec

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
SEEDED_INIT = "seeded-init"
BACKBONES = ("resnet18", "resnet50", "alexnet")
SPATIAL_STRIDE = 8
SPATIAL_CHANNELS = 128


class BackboneError(ValueError):
    """A backbone that cannot be built: unknown name, unreadable or mismatched weights file."""


# ------------------------------------------------------------------------------------------ modules
class Conv2d(nn.Module):
    """torch.nn.Conv2d (square kernel, symmetric zero padding) with nn.Conv's parameters: kernel HWIO, bias."""
    features: int
    kernel_size: int
    stride: int
    padding: int
    use_bias: bool

    @nn.compact
    def __call__(self, x):
        k, s = self.kernel_size, self.stride
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (k, k, x.shape[-1], self.features))
        padding = ((self.padding, self.padding),) * 2
        dimensions = ("NHWC", "HWIO", "NHWC")
        if min(x.shape[1:3]) < k:
            # on maps smaller than the kernel (layer4 of a ResNet at 2x2, i.e. 64x64 crops) the
            # convolution runs as im2col + matmul. Patch features are ordered (c, kh, kw).
            patches = jax.lax.conv_general_dilated_patches(x, (k, k), (s, s), padding, dimension_numbers=dimensions)
            y = patches @ kernel.transpose(2, 0, 1, 3).reshape(-1, self.features)
        else:
            y = jax.lax.conv_general_dilated(x, kernel, (s, s), padding, dimension_numbers=dimensions)
        if self.use_bias:
            y = y + self.param("bias", nn.initializers.zeros, (self.features,))
        return y


def _conv(features: int, kernel: int, stride: int, padding: int, name: str, use_bias: bool = False) -> Conv2d:
    return Conv2d(features, kernel, stride, padding, use_bias, name=name)


def _batch_norm(name: str, calibrate: bool) -> nn.BatchNorm:
    # momentum 0: one calibration pass sets the running statistics to that batch's statistics.
    return nn.BatchNorm(use_running_average=not calibrate, momentum=0.0, epsilon=1e-5, name=name)


class BasicBlock(nn.Module):
    """torchvision.models.resnet.BasicBlock: 3x3 -> 3x3, identity or 1x1 projection shortcut."""
    planes: int
    stride: int
    project: bool
    expansion = 1

    @nn.compact
    def __call__(self, x, calibrate: bool):
        out = nn.relu(_batch_norm("bn1", calibrate)(_conv(self.planes, 3, self.stride, 1, "conv1")(x)))
        out = _batch_norm("bn2", calibrate)(_conv(self.planes, 3, 1, 1, "conv2")(out))
        return nn.relu(out + _shortcut(self, x, self.planes, calibrate))


class Bottleneck(nn.Module):
    """torchvision.models.resnet.Bottleneck (ResNet v1.5: the stride sits on the 3x3 conv)."""
    planes: int
    stride: int
    project: bool
    expansion = 4

    @nn.compact
    def __call__(self, x, calibrate: bool):
        out = nn.relu(_batch_norm("bn1", calibrate)(_conv(self.planes, 1, 1, 0, "conv1")(x)))
        out = nn.relu(_batch_norm("bn2", calibrate)(_conv(self.planes, 3, self.stride, 1, "conv2")(out)))
        out = _batch_norm("bn3", calibrate)(_conv(self.planes * 4, 1, 1, 0, "conv3")(out))
        return nn.relu(out + _shortcut(self, x, self.planes * 4, calibrate))


def _shortcut(block: nn.Module, x, features: int, calibrate: bool):
    if not block.project:
        return x
    projected = _conv(features, 1, block.stride, 0, "downsample_0")(x)
    return _batch_norm("downsample_1", calibrate)(projected)


class ResNet(nn.Module):
    """torchvision ResNet; returns every output a caller may ask for (jit drops the unused ones)."""
    block: type[BasicBlock] | type[Bottleneck]
    stage_sizes: tuple[int, ...]
    num_classes: int = 1000

    @nn.compact
    def __call__(self, x, calibrate: bool = False) -> dict:
        x = nn.relu(_batch_norm("bn1", calibrate)(_conv(64, 7, 2, 3, "conv1")(x)))
        x = nn.max_pool(x, (3, 3), strides=(2, 2), padding=((1, 1), (1, 1)))
        outputs = {}
        in_channels = 64
        for stage, blocks in enumerate(self.stage_sizes):
            planes = 64 * 2 ** stage
            for i in range(blocks):
                stride = 2 if stage > 0 and i == 0 else 1
                project = i == 0 and (stride != 1 or in_channels != planes * self.block.expansion)
                x = self.block(planes, stride, project, name=f"layer{stage + 1}_{i}")(x, calibrate)
                in_channels = planes * self.block.expansion
            outputs[f"layer{stage + 1}"] = x
        outputs["embed"] = x.mean(axis=(1, 2))
        outputs["logits"] = nn.Dense(self.num_classes, name="fc")(outputs["embed"])
        return outputs


def adaptive_avg_pool(x, out_size: int):
    """torch.nn.AdaptiveAvgPool2d on NHWC: cell i spans [floor(i*H/out), ceil((i+1)*H/out))."""
    def cells(length):
        return [(i * length // out_size, math.ceil((i + 1) * length / out_size)) for i in range(out_size)]
    rows = [jnp.stack([x[:, h0:h1, w0:w1].mean(axis=(1, 2)) for w0, w1 in cells(x.shape[2])], axis=1)
            for h0, h1 in cells(x.shape[1])]
    return jnp.stack(rows, axis=1)


class AlexNet(nn.Module):
    """torchvision.models.AlexNet. `embed` is fc7: the 4096-d output of classifier.4 after its ReLU."""
    num_classes: int = 1000

    @nn.compact
    def __call__(self, x, calibrate: bool = False) -> dict:
        del calibrate  # no BatchNorm in AlexNet
        x = nn.relu(_conv(64, 11, 4, 2, "features_0", use_bias=True)(x))
        x = nn.max_pool(x, (3, 3), strides=(2, 2))
        x = nn.relu(_conv(192, 5, 1, 2, "features_3", use_bias=True)(x))
        x = nn.max_pool(x, (3, 3), strides=(2, 2))
        x = nn.relu(_conv(384, 3, 1, 1, "features_6", use_bias=True)(x))
        x = nn.relu(_conv(256, 3, 1, 1, "features_8", use_bias=True)(x))
        x = nn.relu(_conv(256, 3, 1, 1, "features_10", use_bias=True)(x))
        x = nn.max_pool(x, (3, 3), strides=(2, 2))
        x = adaptive_avg_pool(x, 6)
        # torch flattens NCHW: channel-major order, which classifier.1's weight columns follow.
        x = x.transpose(0, 3, 1, 2).reshape(x.shape[0], -1)
        fc6 = nn.relu(nn.Dense(4096, name="classifier_1")(x))
        fc7 = nn.relu(nn.Dense(4096, name="classifier_4")(fc6))
        return {"embed": fc7, "logits": nn.Dense(self.num_classes, name="classifier_6")(fc7)}


def make_module(name: str) -> nn.Module:
    if name == "resnet18":
        return ResNet(BasicBlock, (2, 2, 2, 2))
    if name == "resnet50":
        return ResNet(Bottleneck, (3, 4, 6, 3))
    if name == "alexnet":
        return AlexNet()
    raise BackboneError(f"unknown backbone '{name}' (choose one of {', '.join(BACKBONES)})")


EMBED_DIM = {"resnet18": 512, "resnet50": 2048, "alexnet": 4096}


# ------------------------------------------------------------------------------ torchvision mapping
_LEAF_TO_TORCH = {("params", "kernel"): "weight", ("params", "bias"): "bias", ("params", "scale"): "weight",
                  ("batch_stats", "mean"): "running_mean", ("batch_stats", "var"): "running_var"}


def _torch_key(path: tuple[str, ...]) -> str:
    collection, *modules, leaf = path
    return ".".join(m.replace("_", ".") for m in modules) + "." + _LEAF_TO_TORCH[(collection, leaf)]


def _to_flax_layout(array: np.ndarray) -> np.ndarray:
    if array.ndim == 4:
        return array.transpose(2, 3, 1, 0)  # OIHW -> HWIO
    if array.ndim == 2:
        return array.T                      # (out, in) -> (in, out)
    return array


def _torch_shape(flax_shape: tuple[int, ...]) -> tuple[int, ...]:
    if len(flax_shape) == 4:
        h, w, i, o = flax_shape
        return (o, i, h, w)
    if len(flax_shape) == 2:
        return tuple(reversed(flax_shape))
    return tuple(flax_shape)


def _flax_shapes(name: str) -> dict[tuple[str, ...], tuple[int, ...]]:
    """Flattened variable path -> shape of backbone `name` (traced, nothing computed)."""
    shapes = jax.eval_shape(make_module(name).init, jax.random.key(0), jnp.zeros((1, 64, 64, 3)))
    return {path: tuple(leaf.shape) for path, leaf in traverse_util.flatten_dict(shapes).items()}


def expected_tensors(name: str) -> dict[str, tuple[int, ...]]:
    """torchvision state-dict key -> shape that backbone `name` needs (num_batches_tracked excluded)."""
    return {_torch_key(path): _torch_shape(shape) for path, shape in _flax_shapes(name).items()}


def read_state_dict(path: str | Path) -> dict[str, np.ndarray]:
    """A torchvision state dict from .safetensors, .npz, or .pth/.pt (the last only where torch is installed)."""
    path = Path(path)
    if not path.is_file():
        raise BackboneError(f"{path}: no such weights file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".safetensors":
            from safetensors.numpy import load_file
            return load_file(str(path))
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        if suffix in (".pth", ".pt"):
            try:
                import torch
            except ImportError:
                raise BackboneError(f"{path}: reading .pth needs torch, which is not installed; convert it to "
                                    f".safetensors as the README shows") from None
            state = torch.load(path, map_location="cpu", weights_only=True)
            return {k: v.numpy() for k, v in state.items()}
    except BackboneError:
        raise
    except Exception as e:  # truncated or foreign file: name it in one line
        raise BackboneError(f"{path}: unreadable weights file ({type(e).__name__}: {e})".splitlines()[0]) from None
    raise BackboneError(f"{path}: weights must be .safetensors, .npz or .pth, not '{suffix}'")


def import_state_dict(name: str, state: Mapping[str, np.ndarray], source: str = "state dict") -> dict:
    """Flax variables of backbone `name` from a torchvision state dict; every tensor is checked by name."""
    expected = expected_tensors(name)
    for key, shape in expected.items():
        if key not in state:
            raise BackboneError(f"{source}: missing tensor '{key}' of shape {shape} for {name}")
        if tuple(state[key].shape) != shape:
            raise BackboneError(f"{source}: tensor '{key}' has shape {tuple(state[key].shape)}, "
                                f"{name} expects {shape}")
        if not np.isfinite(state[key]).all():
            raise BackboneError(f"{source}: tensor '{key}' holds NaN or inf")
    for key in state:
        if key not in expected and not key.endswith("num_batches_tracked"):
            raise BackboneError(f"{source}: unexpected tensor '{key}' for {name}")
    flat = {path: _to_flax_layout(np.asarray(state[_torch_key(path)], np.float32)) for path in _flax_shapes(name)}
    return traverse_util.unflatten_dict(flat)


@partial(jax.jit, static_argnames="module")
def _calibrated_batch_stats(module: nn.Module, variables, images):
    _, updated = module.apply(variables, images, calibrate=True, mutable=["batch_stats"])
    return updated["batch_stats"]


def seeded_variables(name: str, seed: int) -> dict:
    """He-normal weights, zero biases, then BatchNorm statistics calibrated on a seeded noise batch."""
    rng = np.random.default_rng(seed)
    flat = {}
    for path, shape in _flax_shapes(name).items():
        if path[-1] == "kernel":
            fan_in = int(np.prod(shape[:-1]))
            flat[path] = (rng.standard_normal(shape, np.float32) * np.sqrt(2.0 / fan_in)).astype(np.float32)
        else:  # BatchNorm scale and variance 1, biases and means 0
            flat[path] = np.full(shape, 1.0 if path[-1] in ("scale", "var") else 0.0, np.float32)
    variables = traverse_util.unflatten_dict(flat)
    if "batch_stats" not in variables:
        return variables
    noise = (rng.uniform(0.0, 1.0, (8, 64, 64, 3)).astype(np.float32) - IMAGENET_MEAN) / IMAGENET_STD
    batch_stats = _calibrated_batch_stats(make_module(name), variables, noise)
    return {"params": variables["params"], "batch_stats": jax.device_get(batch_stats)}


# ---------------------------------------------------------------------------------------- inference
@partial(jax.jit, static_argnames=("module", "outputs"))
def _forward(module: nn.Module, outputs: tuple[str, ...], variables, images):
    x = images.astype(jnp.float32)
    if images.dtype == jnp.uint8:
        x = x / 255.0
    result = module.apply(variables, (x - IMAGENET_MEAN) / IMAGENET_STD)
    return tuple(result[name] for name in outputs)


@dataclasses.dataclass
class Backbone:
    name: str
    weights_label: str          # "seeded-init" or the weights file name (goes into meta.json)
    module: nn.Module
    variables: dict             # replicated over `mesh`
    mesh: jax.sharding.Mesh     # 1-D mesh "batch" over the devices the batch is sharded across

    @property
    def embed_dim(self) -> int:
        return EMBED_DIM[self.name]

    @property
    def num_devices(self) -> int:
        return self.mesh.size

    def outputs(self, images, names: tuple[str, ...]) -> tuple[np.ndarray, ...]:
        """One forward pass, several outputs ("embed", "logits", "layer1".."layer4"; alexnet: "embed", "logits").

        images: NHWC RGB, float in [0, 1] or uint8; ImageNet normalisation is applied inside. The batch is
        padded to a multiple of the device count and sharded over the mesh."""
        images = np.asarray(images)
        if images.ndim != 4 or images.shape[-1] != 3:
            raise BackboneError(f"{self.name}: images must be [B, H, W, 3], got {images.shape}")
        batch = images.shape[0]
        padded = -batch % self.num_devices
        if padded:
            images = np.concatenate([images, np.zeros((padded, *images.shape[1:]), images.dtype)])
        sharded = jax.device_put(images, NamedSharding(self.mesh, PartitionSpec("batch")))
        results = _forward(self.module, tuple(names), self.variables, sharded)
        return tuple(np.asarray(r)[:batch] for r in results)

    def embed(self, images) -> np.ndarray:
        """Global feature [B, D]: ResNet average pool (512 / 2048), AlexNet fc7 after ReLU (4096)."""
        return self.outputs(images, ("embed",))[0]

    def spatial(self, images) -> np.ndarray:
        """ResNet-18 conv1..layer2 map [B, H/8, W/8, 128] (the history network's and RM's input)."""
        if self.name != "resnet18":
            raise BackboneError(f"the spatial map is ResNet-18's conv1..layer2; {self.name} has none")
        return self.outputs(images, ("layer2",))[0]


def batch_mesh(devices=None) -> jax.sharding.Mesh:
    devices = list(devices or jax.devices())
    return jax.make_mesh((len(devices),), ("batch",), axis_types=(AxisType.Auto,), devices=devices)


def load_backbone(name: str, weights: str | Path | None = None, seed: int = 0, devices=None) -> Backbone:
    """Backbone `name` with torchvision weights from `weights`, or seeded-init without a file."""
    if weights is None:
        return backbone_from_variables(name, seeded_variables(name, seed), SEEDED_INIT, devices)
    variables = import_state_dict(name, read_state_dict(weights), source=str(weights))
    return backbone_from_variables(name, variables, Path(weights).name, devices)


def backbone_from_variables(name: str, variables: dict, label: str, devices=None) -> Backbone:
    """A Backbone over Flax variables already in memory (e.g. `import_state_dict` of a dict in hand)."""
    mesh = batch_mesh(devices)
    replicated = jax.device_put(variables, NamedSharding(mesh, PartitionSpec()))
    return Backbone(name, label, make_module(name), replicated, mesh)
