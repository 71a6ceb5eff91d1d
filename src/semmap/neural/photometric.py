"""The last tracked frame as a second, sharp colour reference for tracking (direct image alignment, as DVO-SLAM).

The CPU-sized field's colour is blurred by a centimetre or two, so along a plain wall seen sideways neither its
colour nor the depth fixes the camera. The previous frame's own pixels are sharp: a point of the new frame, moved
into the previous camera and projected, should meet the colour it had there. Sampling that image at world points
makes it a function of the point, so the Gauss-Newton tracker takes its gradient as it takes the field's.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.geometry.se3 import invert


@dataclass(frozen=True)
class ReferenceFrame:
    """A tracked frame: rgb (3,H,W) in [0,1], depth (H,W) metres (0 = none), K (3,3), T_wc (4,4) its tracked pose.
    A point whose depth in this camera differs from the frame's own depth there by more than `occlusion` metres is
    hidden (or the depth is missing) and gives no colour."""

    rgb: Tensor
    depth: Tensor
    K: Tensor
    T_wc: Tensor
    occlusion: float = 0.05

    def sample(self, world: Tensor) -> tuple[Tensor, Tensor]:
        """World points (M,3) -> the frame's bilinear colour at their projections (M,3) and whether each is seen:
        in front of the camera, inside the image by a pixel, and not hidden (M,) bool."""
        T_cw = invert(self.T_wc.to(world))
        camera = world @ T_cw[:3, :3].T + T_cw[:3, 3]
        z = camera[:, 2]
        K = self.K.to(world)
        u = K[0, 0] * camera[:, 0] / z.clamp_min(1e-6) + K[0, 2]  # pixel centres at integers
        v = K[1, 1] * camera[:, 1] / z.clamp_min(1e-6) + K[1, 2]
        H, W = self.depth.shape
        inside = (z > 0.05) & (u >= 1) & (u <= W - 2) & (v >= 1) & (v <= H - 2)
        grid = torch.stack([2 * u / (W - 1) - 1, 2 * v / (H - 1) - 1], dim=-1)[None, None]  # (1,1,M,2)
        colour = F.grid_sample(self.rgb[None].to(world), grid, mode="bilinear", align_corners=True)[0, :, 0].T
        seen_depth = F.grid_sample(self.depth[None, None].to(world), grid, mode="nearest", align_corners=True)[0, 0, 0]
        visible = inside & (seen_depth > 0) & ((seen_depth - z).abs() < self.occlusion)
        return colour, visible
