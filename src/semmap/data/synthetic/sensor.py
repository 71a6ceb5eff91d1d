"""A structured-light depth sensor model (Kinect-like) and colour sensor noise."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor


def axial_sigma(z: Tensor) -> Tensor:
    """Axial depth noise std (m) of a Kinect-class sensor: grows with the square of the distance."""
    return 0.0012 + 0.0019 * (z - 0.4).clamp_min(0) ** 2


def noisy_depth(z: Tensor, cos_incidence: Tensor, is_glass: Tensor, generator: torch.Generator,
                min_range: float = 0.35, max_range: float = 7.0) -> Tensor:
    """Ideal z-depth (H,W) -> measured depth (H,W) with axial noise and the usual dropouts (0 = no reading).

    Dropouts: out of range, grazing incidence, glass, a band at depth discontinuities, small random holes.
    """
    noise = torch.randn(z.shape, generator=generator) * axial_sigma(z)
    measured = z + noise
    invalid = (z < min_range) | (z > max_range) | (cos_incidence < 0.12)
    invalid |= is_glass & (torch.rand(z.shape, generator=generator) < 0.85)
    # discontinuities: the depth of a neighbour differs by more than 6% -> the pattern is lost there
    padded = F.pad(z[None, None], (1, 1, 1, 1), mode="replicate")[0, 0]
    jump = torch.zeros_like(z, dtype=torch.bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        neighbour = padded[dy:dy + z.shape[0], dx:dx + z.shape[1]]
        jump |= (neighbour - z).abs() > 0.06 * z
    invalid |= jump & (torch.rand(z.shape, generator=generator) < 0.6)
    seeds = (torch.rand(z.shape, generator=generator) < 0.0004).float()
    holes = F.max_pool2d(seeds[None, None], 3, stride=1, padding=1)[0, 0] > 0
    invalid |= holes
    return torch.where(invalid, torch.zeros_like(measured), measured)


def depth_to_mm(depth_m: Tensor) -> np.ndarray:
    """Metres (H,W) -> uint16 millimetres as depth PNGs store them (0 stays 0)."""
    return np.clip(np.round(depth_m.numpy() * 1000.0), 0, 65535).astype(np.uint16)


def noisy_colour(rgb: Tensor, generator: torch.Generator, sigma: float = 0.012) -> np.ndarray:
    """Colour (H,W,3) in [0,1] -> uint8 with photon-like noise."""
    noisy = rgb + torch.randn(rgb.shape, generator=generator) * sigma
    return (noisy.clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy()
