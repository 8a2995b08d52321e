"""Scene and motion encoders shared by the goal and reward models.

* :class:`SceneFCN`: a small fully convolutional network trained from scratch on the
  heading-aligned crop (no ImageNet weights can be downloaded here). Input features are
  chosen by ``features``: ``rgb`` (the image), ``seg`` (Luna walkable fraction + Y-Net
  labels one-hot), or ``both``. Output: one map per grid cell.
* :class:`MotionGRU`: a GRU over the history (agent frame, cell units) giving activations
  over ``orientations x distances`` polar bins, mapped onto the grid by the fixed bilinear
  matrix of :func:`~forecaster.models.p2t.grid.polar_to_grid_matrix`.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from forecaster.models.p2t.grid import GridSpec, polar_to_grid_matrix

FEATURES = ("rgb", "seg", "both")
# "zeros" lets the FCN read the position of a cell from the border (issue 14: the reward's scene
# branch used it to learn a scene-independent bowl); "replicate" makes it translation-equivariant.
PADDINGS = ("zeros", "replicate")
MOTIONS = ("map", "bias")
YNET_LABELS = 5


def feature_channels(features: str) -> int:
    if features not in FEATURES:
        raise ValueError(f"unknown scene features {features!r}; expected one of {FEATURES}")
    return {"rgb": 4, "seg": 2 + YNET_LABELS, "both": 5 + YNET_LABELS}[features]


def scene_input(crops: torch.Tensor, features: str) -> torch.Tensor:
    """float [B, C, S, S] network input from uint8 crops [B, 6, S, S] (see dataset.CHANNELS)."""
    x = crops.float()
    inside = x[:, 5:6] / 255.0
    parts = []
    if features in ("rgb", "both"):
        parts.append((x[:, :3] / 255.0 - 0.45) / 0.25 * inside)
    if features in ("seg", "both"):
        parts.append(x[:, 3:4] / 255.0)
        lab = crops[:, 4].long()
        parts.append(torch.stack([(lab == k).float() for k in range(1, YNET_LABELS + 1)], dim=1))
    parts.append(inside)
    return torch.cat(parts, dim=1)


class SceneFCN(nn.Module):
    """Crop [B, C, S, S] -> maps [B, out, size, size]; S = size * crop_per_cell (a power of 2 factor)."""

    def __init__(self, grid: GridSpec, features: str = "seg", width: int = 32, out: int = 1, padding: str = "zeros"):
        super().__init__()
        if padding not in PADDINGS:
            raise ValueError(f"unknown FCN padding {padding!r}; expected one of {PADDINGS}")
        self.features, self.padding = features, padding
        pools = int(round(math.log2(grid.crop_per_cell)))
        if 2 ** pools != grid.crop_per_cell:
            raise ValueError(f"crop_per_cell must be a power of 2, got {grid.crop_per_cell}")
        c_in = feature_channels(features)
        layers: list[nn.Module] = []
        c = c_in
        for i in range(pools):
            w = width // 2 if i == 0 and pools > 1 else width
            layers += [nn.Conv2d(c, w, 3, padding=1, padding_mode=padding), nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            c = w
        for dil in (1, 2, 4, 8):
            layers += [nn.Conv2d(c, width, 3, padding=dil, dilation=dil, padding_mode=padding), nn.ReLU(inplace=True)]
            c = width
        layers.append(nn.Conv2d(c, out, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        return self.net(scene_input(crops, self.features))


class MotionGRU(nn.Module):
    """History [B, 8, 2] (cells, agent frame) -> polar activations [B, O, D] and grid map [B, size, size]."""

    def __init__(self, grid: GridSpec, hidden: int = 64):
        super().__init__()
        self.grid = grid
        self.gru = nn.GRU(4, hidden, batch_first=True)
        self.head = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(inplace=True),
                                  nn.Linear(hidden, grid.orientations * grid.distances))
        m = polar_to_grid_matrix(grid.size, grid.orientations, grid.distances)
        self.register_buffer("polar_to_grid", torch.tensor(m, dtype=torch.float32), persistent=False)

    def polar(self, hist: torch.Tensor) -> torch.Tensor:
        vel = torch.diff(hist, dim=1, prepend=hist[:, :1])
        _, h = self.gru(torch.cat((hist, vel), dim=-1))
        return self.head(h[-1]).view(-1, self.grid.orientations, self.grid.distances)

    def forward(self, hist: torch.Tensor) -> torch.Tensor:
        a = self.polar(hist).flatten(1)
        return (a @ self.polar_to_grid.T).view(-1, self.grid.size, self.grid.size)


class MotionBias(nn.Module):
    """History [B, 8, 2] -> one value per agent, broadcast to the grid [B, size, size].

    The reward's motion branch in issue 14: a per-agent step cost (e.g. from the speed), which
    cannot encode where in the grid a cell is, so the spatial structure must come from the scene."""

    def __init__(self, grid: GridSpec, hidden: int = 64):
        super().__init__()
        self.grid = grid
        self.gru = nn.GRU(4, hidden, batch_first=True)
        self.head = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 1))

    def forward(self, hist: torch.Tensor) -> torch.Tensor:
        vel = torch.diff(hist, dim=1, prepend=hist[:, :1])
        _, h = self.gru(torch.cat((hist, vel), dim=-1))
        return self.head(h[-1])[:, :, None].expand(-1, self.grid.size, self.grid.size)


class SceneMotionModel(nn.Module):
    """The paper's two-branch structure: (scene map, motion map), each [B, size, size].

    ``padding``: the scene FCN's padding (see PADDINGS); ``motion``: ``map`` (polar motion map,
    :class:`MotionGRU`) or ``bias`` (one value per agent, :class:`MotionBias`)."""

    def __init__(self, grid: GridSpec, features: str = "seg", width: int = 32, hidden: int = 64,
                 padding: str = "zeros", motion: str = "map"):
        super().__init__()
        if motion not in MOTIONS:
            raise ValueError(f"unknown motion branch {motion!r}; expected one of {MOTIONS}")
        self.grid = grid
        self.features, self.motion_kind = features, motion
        self.scene = SceneFCN(grid, features, width, padding=padding)
        self.motion = MotionGRU(grid, hidden) if motion == "map" else MotionBias(grid, hidden)

    def branches(self, crops: torch.Tensor, hist: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.scene(crops)[:, 0], self.motion(hist)

    def config(self) -> dict:
        return {"grid": self.grid.as_dict(), "features": self.features,
                "width": self.scene.net[-1].in_channels, "hidden": self.motion.gru.hidden_size,
                "padding": self.scene.padding, "motion": self.motion_kind}
