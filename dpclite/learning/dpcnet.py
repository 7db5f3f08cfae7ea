"""DPC-Net (paper, figure 2): a fully convolutional network from two stereo pairs to a
Lie-algebra correction.

Structure, as the paper and the authors' layers (utiasSTARS/dpc-net) give it:

- a **tower** shared by the two time steps: the stereo pair of one instant stacked on
  channels (6 channels for RGB, 2 for gray; the left image alone for the monocular
  rotation/yaw variants), then 3x3 convolutions ``C -> 64`` (stride 2), ``64 -> 64``
  (stride 2), ``64 -> 128`` (stride 1);
- the two towers' outputs concatenated on channels (256), then 3x3 convolutions with
  stride 2 to 256, 512, 1024, 4096, 4096 and 6 channels: 6 for every target (the authors'
  pose, rotation and yaw networks all end their trunk so; a 1-channel block would let
  dropout silence the whole yaw signal in a tenth of the steps);
- every 3x3 convolution is followed by a PReLU and dropout; there is no pooling and no
  batch norm (downsampling is by stride);
- a final linear convolution whose kernel covers what is left of the image (1 x 2 for a
  120 x 400 input) maps those 6 channels to one vector: 6 numbers ``xi = [rho; phi]`` for
  pose, 3 ``phi`` for rotation, 1 yaw angle. It starts at zero, so the untrained network
  predicts the identity correction exactly.

Presets share this one code path: ``paper`` (the widths above, input 120 x 400, about
195.6 M parameters: 195,587,546 for the pose network on RGB pairs, the course's count; the
paper gives none) and ``small`` (the same layout, narrower and shallower, input 32 x 96,
under 1 M parameters, trainable on a laptop CPU: 32 x 96 costs 2.5x fewer multiply-adds than
48 x 160, and its final convolution covers 1 x 2 cells, as the paper's does).

``dpcnet-residual`` (beyond the paper) adds the VO's own estimate ``xi_hat`` late, after
the convolutions: the image features and ``xi_hat`` go through a small head whose last
layer starts at zero, and the output is added to a fixed linear correction
(:class:`dpclite.learning.baselines.LinearCorrector`). The untrained model is exactly
the linear corrector; what training adds is what only the images can tell.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

OUTPUT_DIMS = {"pose": 6, "rotation": 3, "yaw": 1}
#: Width of the trunk's last 3x3 block, for every target (the authors' layers): only the final
#: convolution maps to the output's size. Never narrower than the output.
LAST_BLOCK_WIDTH = 6
#: Part of :meth:`DPCNet.config`. 2: the last 3x3 block has ``max(6, out_dim)`` channels; before, it
#: had ``out_dim`` (1 for yaw, 3 for rotation: different layers, whose weights do not load).
ARCHITECTURE_VERSION = 2


@dataclass(frozen=True)
class Preset:
    """Layer widths and the input size (H, W) of a DPC-Net variant."""

    tower: tuple[int, ...]          # widths of the tower's convolutions
    tower_strides: tuple[int, ...]
    trunk: tuple[int, ...]          # widths after the concatenation (each stride 2), before the output layer
    input_size: tuple[int, int]     # (H, W)
    dropout: float = 0.1
    head_width: int = 64            # dpcnet-residual: width of the late-fusion head


PRESETS = {
    "paper": Preset(tower=(64, 64, 128), tower_strides=(2, 2, 1), trunk=(256, 512, 1024, 4096, 4096),
                    input_size=(120, 400)),
    "small": Preset(tower=(16, 32, 32), tower_strides=(2, 2, 1), trunk=(64, 128, 192),
                    input_size=(32, 96)),
}


def conv_block(c_in: int, c_out: int, stride: int, dropout: float) -> nn.Sequential:
    """3x3 convolution (padding 1), PReLU, dropout: one of figure 2's blue blocks."""
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1), nn.PReLU(c_out), nn.Dropout2d(dropout))


def _out_size(n: int, stride: int) -> int:
    return (n + 2 - 3) // stride + 1


class DPCNet(nn.Module):
    """Two image stacks ``[B, 2, C, H, W]`` (time steps t_i and t_i+dp) -> ``[B, out_dim]``.

    ``in_channels``: channels of one time step's stack (6: RGB stereo pair, 2: gray pair,
    3 or 1: the left image alone). ``target``: ``"pose"``, ``"rotation"`` or ``"yaw"``.
    ``residual_dim``: 0 for the image-only network; 6 for ``dpcnet-residual``, which also
    takes ``xi_hat`` ``[B, 6]`` (already normalised by the caller) in :meth:`forward`.
    """

    def __init__(self, preset: str | Preset = "small", in_channels: int = 6, target: str = "pose",
                 residual_dim: int = 0, input_size: tuple[int, int] | None = None):
        super().__init__()
        p = PRESETS[preset] if isinstance(preset, str) else preset
        if target not in OUTPUT_DIMS:
            raise ValueError(f"target must be one of {sorted(OUTPUT_DIMS)}, got {target!r}")
        self.preset = p
        self.preset_name = preset if isinstance(preset, str) else "custom"
        self.target = target
        self.in_channels = in_channels
        self.residual_dim = residual_dim
        self.input_size = tuple(input_size or p.input_size)
        out_dim = OUTPUT_DIMS[target]
        h, w = self.input_size
        layers, c = [], in_channels
        for width, stride in zip(p.tower, p.tower_strides):
            layers.append(conv_block(c, width, stride, p.dropout))
            c = width
            h, w = _out_size(h, stride), _out_size(w, stride)
        self.tower = nn.Sequential(*layers)
        trunk, c = [], 2 * c
        widths = (*p.trunk, max(LAST_BLOCK_WIDTH, out_dim)) if not residual_dim else p.trunk
        for width in widths:
            trunk.append(conv_block(c, width, 2, p.dropout))
            c = width
            h, w = _out_size(h, 2), _out_size(w, 2)
        if h < 1 or w < 1:
            raise ValueError(f"input {self.input_size} is too small for preset {self.preset_name}")
        self.trunk = nn.Sequential(*trunk)
        self.feature_shape = (c, h, w)
        if residual_dim:
            self.reduce = nn.Conv2d(c, p.head_width, (h, w))  # features -> one vector
            self.head = nn.Sequential(nn.Linear(p.head_width + residual_dim, p.head_width), nn.PReLU(p.head_width),
                                      nn.Linear(p.head_width, out_dim))
            last = self.head[-1]
        else:
            self.final = nn.Conv2d(c, out_dim, (h, w))  # 6 -> out_dim: the 1x2 convolution of a 120x400 input
            last = self.final
        nn.init.zeros_(last.weight)  # the untrained network predicts exactly zero (the identity correction)
        nn.init.zeros_(last.bias)

    def config(self) -> dict:
        """What :func:`from_config` needs to rebuild this network."""
        return dict(preset=asdict(self.preset), preset_name=self.preset_name, in_channels=self.in_channels,
                    target=self.target, residual_dim=self.residual_dim, input_size=list(self.input_size),
                    version=ARCHITECTURE_VERSION)

    def forward(self, images: torch.Tensor, xi_hat: torch.Tensor | None = None) -> torch.Tensor:
        if images.ndim != 5 or images.shape[1] != 2 or images.shape[2] != self.in_channels \
                or tuple(images.shape[-2:]) != self.input_size:
            raise ValueError(f"DPCNet expects images [B, 2, {self.in_channels}, {self.input_size[0]}, "
                             f"{self.input_size[1]}], got {list(images.shape)}")
        b = images.shape[0]
        towers = self.tower(images.flatten(0, 1))  # both time steps through the shared tower
        feats = self.trunk(towers.unflatten(0, (b, 2)).flatten(1, 2))
        if not self.residual_dim:
            return self.final(feats).flatten(1)
        if xi_hat is None or xi_hat.shape != (b, self.residual_dim):
            raise ValueError(f"dpcnet-residual needs xi_hat [B, {self.residual_dim}]")
        vec = self.reduce(feats).flatten(1)
        return self.head(torch.cat([vec, xi_hat], dim=1))


def from_config(config: dict) -> DPCNet:
    """Rebuild a :class:`DPCNet` from :meth:`DPCNet.config`.

    A configuration without a version is of version 1, whose image-only rotation and yaw networks
    narrowed the last 3x3 block to 3 and 1 channels: those are refused (their weights fit no
    network this code builds); the pose network and the residual variants did not change and load.
    """
    version = config.get("version", 1)
    narrowed = not config["residual_dim"] and OUTPUT_DIMS.get(config["target"], LAST_BLOCK_WIDTH) < LAST_BLOCK_WIDTH
    if version != ARCHITECTURE_VERSION and (version != 1 or narrowed):
        raise ValueError(f"a {config['target']} network of architecture version {version}: this code builds version "
                         f"{ARCHITECTURE_VERSION} (the last 3x3 block keeps {LAST_BLOCK_WIDTH} channels for every "
                         f"target); retrain the model")
    p = dict(config["preset"])
    preset = Preset(**{k: tuple(v) if isinstance(v, list) else v for k, v in p.items()})
    if config.get("preset_name") in PRESETS and PRESETS[config["preset_name"]] == preset:
        preset = config["preset_name"]
    return DPCNet(preset, config["in_channels"], config["target"], config["residual_dim"],
                  tuple(config["input_size"]))


def n_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
