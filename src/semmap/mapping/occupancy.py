"""OctoMap's occupancy model: log-odds hit / miss updates with clamping, in float32 as OctoMap stores them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from semmap.errors import ConfigError


def logodds(p: float) -> float:
    """log(p / (1 - p)) rounded to float32, as octomap::logodds does."""
    return float(np.float32(math.log(p / (1.0 - p))))


@dataclass(frozen=True)
class OccupancyModel:
    """Sensor model of an occupancy map (OctoMap's defaults: hit 0.7, miss 0.4, clamp 0.1192 / 0.971, threshold 0.5)."""

    prob_hit: float = 0.7
    prob_miss: float = 0.4
    clamp_min: float = 0.1192
    clamp_max: float = 0.971
    occupancy_threshold: float = 0.5

    def __post_init__(self):
        for name in ("prob_hit", "prob_miss", "clamp_min", "clamp_max", "occupancy_threshold"):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise ConfigError(f"map occupancy {name} must lie strictly between 0 and 1, got {value}")
        if not self.prob_hit > 0.5 > self.prob_miss:
            raise ConfigError(f"map occupancy needs prob_hit > 0.5 > prob_miss, got {self.prob_hit} / {self.prob_miss}")
        if not self.clamp_min < self.occupancy_threshold < self.clamp_max:
            raise ConfigError("map occupancy needs clamp_min < occupancy_threshold < clamp_max")

    @property
    def hit(self) -> float:
        return logodds(self.prob_hit)

    @property
    def miss(self) -> float:
        return logodds(self.prob_miss)

    @property
    def lo(self) -> float:
        return logodds(self.clamp_min)

    @property
    def hi(self) -> float:
        return logodds(self.clamp_max)

    @property
    def threshold(self) -> float:
        return logodds(self.occupancy_threshold)

    def update(self, values: Tensor, hit: bool) -> Tensor:
        """Log-odds (N,) float32 after one hit (or miss) each, clamped: OctoMap's updateNodeLogOdds."""
        delta = torch.tensor(self.hit if hit else self.miss, dtype=torch.float32, device=values.device)
        return (values + delta).clamp(self.lo, self.hi)

    def occupied(self, values: Tensor) -> Tensor:
        """(N,) bool: log-odds at or above the threshold (OctoMap's isNodeOccupied)."""
        return values >= self.threshold
