"""The records that cross layers: intrinsics, RGB-D frames, trajectories."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor


MAX_FIELD_OF_VIEW_DEG = 170.0  # wider is no pinhole camera


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera: focal lengths and principal point in pixels, image size."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def K(self) -> Tensor:
        """(3,3) float64 camera matrix."""
        return torch.tensor(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=torch.float64
        )

    @classmethod
    def from_matrix(cls, K, width: int, height: int) -> "Intrinsics":
        K = torch.as_tensor(K, dtype=torch.float64)
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))

    def problem(self) -> str | None:
        """Why these cannot be a real pinhole camera's (None when they can): all values finite, an image of at least
        one pixel, focal lengths > 0 that give a field of view under 170 degrees, the principal point in the image."""
        bad = [k for k in ("fx", "fy", "cx", "cy") if not math.isfinite(getattr(self, k))]
        if bad:
            return f"{', '.join(bad)} not finite"
        if self.width < 1 or self.height < 1:
            return f"the image is {self.width}x{self.height} pixels"
        for key, focal, size in (("fx", self.fx, self.width), ("fy", self.fy, self.height)):
            if focal <= 0:
                return f"{key} = {focal:g}, a focal length must be > 0"
            if size / (2 * focal) > math.tan(math.radians(MAX_FIELD_OF_VIEW_DEG / 2)):
                return f"{key} = {focal:g} gives a field of view over {MAX_FIELD_OF_VIEW_DEG:g} degrees ({size} pixels)"
        if not (0 <= self.cx <= self.width and 0 <= self.cy <= self.height):
            return f"the principal point ({self.cx:g}, {self.cy:g}) is outside the {self.width}x{self.height} image"
        return None

    def resized(self, height: int, width: int) -> "Intrinsics":
        """Intrinsics of the same camera after resizing the whole image to (height, width).

        Pixel centres are kept aligned (the convention of cv2.resize and align_corners=False).
        """
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5, width, height
        )

    def cropped(self, top: int, left: int, height: int, width: int) -> "Intrinsics":
        """Intrinsics of the window [top:top+height, left:left+width] of the image."""
        return Intrinsics(self.fx, self.fy, self.cx - left, self.cy - top, width, height)


@dataclass
class RGBDFrame:
    """One RGB-D frame in the camera's own pixel grid.

    rgb (3,H,W) float32 in [0,1]; depth (1,H,W) float32 metres, 0 = no reading; K (3,3) float64;
    T_wc (4,4) float64 camera-to-world or None; label (H,W) int64 class ids 0..20 or None.
    """

    rgb: Tensor
    depth: Tensor
    K: Tensor
    T_wc: Tensor | None = None
    label: Tensor | None = None
    timestamp: float = 0.0
    frame_id: str = ""
    scene: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def height(self) -> int:
        return int(self.depth.shape[-2])

    @property
    def width(self) -> int:
        return int(self.depth.shape[-1])

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_matrix(self.K, self.width, self.height)

    def with_(self, **changes) -> "RGBDFrame":
        """A copy with some fields replaced."""
        return replace(self, **changes)


@dataclass
class Trajectory:
    """Camera poses over time: timestamps (N,) float64 seconds, T_wc (N,4,4) float64 camera-to-world."""

    timestamps: Tensor
    T_wc: Tensor

    def __post_init__(self):
        self.timestamps = torch.as_tensor(self.timestamps, dtype=torch.float64).reshape(-1)
        self.T_wc = torch.as_tensor(self.T_wc, dtype=torch.float64).reshape(-1, 4, 4)
        if self.timestamps.shape[0] != self.T_wc.shape[0]:
            raise ValueError(f"{self.timestamps.shape[0]} timestamps but {self.T_wc.shape[0]} poses")

    def __len__(self) -> int:
        return int(self.timestamps.shape[0])

    @property
    def positions(self) -> Tensor:
        """(N,3) camera centres in the world."""
        return self.T_wc[:, :3, 3]

    def subset(self, index) -> "Trajectory":
        return Trajectory(self.timestamps[index], self.T_wc[index])


@dataclass
class LabelPrediction:
    """What a label source gives for one frame on its prediction grid.

    probs (C,H,W) float32 class probabilities (summing to one over classes where labelled); labelled (H,W) bool:
    pixels that carry a prediction; features (F,H,W) float32 or None: the network's penultimate-layer features
    at the same grid (segmenter sources only).
    """

    probs: Tensor
    labelled: Tensor
    features: Tensor | None = None


@dataclass
class MapElements:
    """A map's elements: positions (M,3) world metres, labels (M,) int64 (1..C-1), confidence (M,) float,
    colours (M,3) RGB in [0,1], probs (M,C) or None, size: the side of an element in metres (0 = points);
    dense: a dense point cloud, thinned to one point per small voxel before it is matched in 3D."""

    positions: Tensor
    labels: Tensor
    confidence: Tensor
    colours: Tensor
    size: float = 0.0
    probs: Tensor | None = None
    dense: bool = False

    def __len__(self) -> int:
        return int(self.positions.shape[0])


@dataclass
class Rendering:
    """A map drawn into a camera: labels (H,W) int64 (0 where it shows nothing), probs (C,H,W) float32 or
    None (maps without class probabilities, or when not asked for), depth (H,W) metres (inf: nothing) or None."""

    labels: Tensor
    probs: Tensor | None = None
    depth: Tensor | None = None
