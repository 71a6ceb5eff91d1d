"""Per-voxel label fusion: the recursive Bayesian rule in log space with a floor, and max fusion."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from semmap.errors import ConfigError
from semmap.mapping.probabilities import predicted_labels


class BayesFusion:
    """p(y | z_1..t) ∝ p(z_t | y) p(y | z_1..t-1): multiply, renormalise; kept as log-probabilities (M,C).

    Measurements and posteriors are floored at `floor` so no class ever reaches probability zero.
    """

    name = "bayes"

    def __init__(self, num_classes: int = 21, floor: float = 1e-4):
        if not 0.0 < floor < 1.0 / num_classes:
            raise ConfigError(f"map fusion floor must lie in (0, 1/num_classes), got {floor}")
        self.num_classes = int(num_classes)
        self.log_floor = math.log(floor)

    def init(self, count: int, device=None) -> dict[str, Tensor]:
        return {"log_probs": torch.full((count, self.num_classes), -math.log(self.num_classes), dtype=torch.float32,
                                        device=device)}

    def grow(self, state: dict[str, Tensor], count: int) -> dict[str, Tensor]:
        extra = self.init(count, state["log_probs"].device)
        return {k: torch.cat([state[k], extra[k]]) for k in state}

    def update(self, state: dict[str, Tensor], slots: Tensor, measurement: Tensor) -> None:
        """Fuse one measurement (K,C) probabilities into the voxels `slots` (K,) (unique)."""
        log_z = measurement.to(torch.float32).clamp_min(math.exp(self.log_floor)).log()
        post = state["log_probs"][slots] + log_z
        post = post - torch.logsumexp(post, dim=1, keepdim=True)
        post = post.clamp_min(self.log_floor)
        state["log_probs"][slots] = post - torch.logsumexp(post, dim=1, keepdim=True)

    def probabilities(self, state: dict[str, Tensor]) -> Tensor:
        return state["log_probs"].exp()

    def labels(self, state: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """(M,) class ids 1..C-1 and their probabilities."""
        probs = self.probabilities(state)
        labels = predicted_labels(probs)
        return labels, probs.gather(1, labels[:, None])[:, 0]


class MaxFusion:
    """Max fusion (Xuan & David's semantic OctoMap): keep one label and a confidence per voxel.

    An observation with the same label averages the confidences; a different label replaces the stored one if
    more confident; either way a disagreement multiplies the surviving confidence by `decay`.
    """

    name = "max"

    def __init__(self, num_classes: int = 21, decay: float = 0.9):
        if not 0.0 < decay <= 1.0:
            raise ConfigError(f"max fusion decay must lie in (0, 1], got {decay}")
        self.num_classes = int(num_classes)
        self.decay = float(decay)

    def init(self, count: int, device=None) -> dict[str, Tensor]:
        return {"label": torch.zeros(count, dtype=torch.uint8, device=device),
                "confidence": torch.zeros(count, dtype=torch.float32, device=device)}

    def grow(self, state: dict[str, Tensor], count: int) -> dict[str, Tensor]:
        extra = self.init(count, state["label"].device)
        return {k: torch.cat([state[k], extra[k]]) for k in state}

    def update(self, state: dict[str, Tensor], slots: Tensor, measurement: Tensor) -> None:
        new_label = predicted_labels(measurement)
        new_conf = measurement.gather(1, new_label[:, None])[:, 0].to(torch.float32)
        old_label = state["label"][slots].long()
        old_conf = state["confidence"][slots]
        fresh = old_label == 0
        same = old_label == new_label
        keep_new = new_conf > old_conf
        label = torch.where(fresh | (~same & keep_new), new_label, old_label)
        conf = torch.where(fresh, new_conf,
                           torch.where(same, (old_conf + new_conf) / 2,
                                       torch.where(keep_new, new_conf, old_conf) * self.decay))
        state["label"][slots] = label.to(torch.uint8)
        state["confidence"][slots] = conf

    def probabilities(self, state: dict[str, Tensor]) -> Tensor:
        """One-hot-like (M,C): the kept label with its confidence, the rest spread evenly."""
        M = state["label"].numel()
        conf = state["confidence"].clamp(0, 1)
        rest = ((1 - conf) / (self.num_classes - 2))[:, None].expand(M, self.num_classes).clone()
        rest[:, 0] = 0
        rest.scatter_(1, state["label"].long()[:, None], conf[:, None])
        return rest

    def labels(self, state: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        return state["label"].long(), state["confidence"]
