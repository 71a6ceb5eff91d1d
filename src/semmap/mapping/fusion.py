"""Per-voxel label fusion: the recursive Bayesian rule in log space with a floor, and max fusion."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from semmap.errors import ConfigError
from semmap.mapping.probabilities import predicted_labels


class BayesFusion:
    """p(y | z_1..t) ∝ p(z_t | y) p(y | z_1..t-1): multiply, renormalise; kept as log-probabilities.

    Measurements and posteriors are floored at `floor` so no class ever reaches probability zero. The update is
    computed in float32; the state is stored in `dtype` (float32, or float16: half the bytes, labels may differ
    where two classes are within float16's rounding). top_k: keep only the k most probable classes per voxel
    (their ids and log-probabilities) and one rest mass spread evenly over the other classes, as semantic octree
    maps do; None (or k >= the number of classes) keeps every class. State: `log_probs` (M,C), or with top_k
    `classes` (M,k) ids, `log_probs` (M,k) and `log_rest` (M,) the log-probability of each class not kept.
    """

    name = "bayes"

    def __init__(self, num_classes: int = 21, floor: float = 1e-4, dtype: str = "float32", top_k: int | None = None):
        if not 0.0 < floor < 1.0 / num_classes:
            raise ConfigError(f"map fusion floor must lie in (0, 1/num_classes), got {floor}")
        if dtype not in ("float32", "float16"):
            raise ConfigError(f"map fusion dtype must be float32 or float16, got {dtype!r}")
        if top_k is not None and not int(top_k) >= 1:
            raise ConfigError(f"map fusion top_k must be null or a whole number >= 1, got {top_k}")
        self.num_classes = int(num_classes)
        self.log_floor = math.log(floor)
        self.dtype = dtype
        self.top_k = None if top_k is None or int(top_k) >= num_classes else int(top_k)  # k >= C: every class
        self._store = getattr(torch, dtype)
        self._ids = torch.uint8 if num_classes <= 256 else torch.int16

    def init(self, count: int, device=None) -> dict[str, Tensor]:
        uniform = -math.log(self.num_classes)
        if self.top_k is None:
            return {"log_probs": torch.full((count, self.num_classes), uniform, dtype=self._store, device=device)}
        k = self.top_k
        return {"classes": torch.arange(k, dtype=self._ids, device=device).expand(count, k).clone(),
                "log_probs": torch.full((count, k), uniform, dtype=self._store, device=device),
                "log_rest": torch.full((count,), uniform, dtype=self._store, device=device)}

    def grow(self, state: dict[str, Tensor], count: int) -> dict[str, Tensor]:
        extra = self.init(count, state["log_probs"].device)
        return {k: torch.cat([state[k], extra[k]]) for k in state}

    def log_posterior(self, state: dict[str, Tensor]) -> Tensor:
        """(M,C) float32 log-probabilities of every class from a (sliced) state."""
        if self.top_k is None:
            return state["log_probs"].to(torch.float32)
        M = state["log_rest"].numel()
        full = state["log_rest"].to(torch.float32)[:, None].expand(M, self.num_classes).clone()
        return full.scatter_(1, state["classes"].long(), state["log_probs"].to(torch.float32))

    def update(self, state: dict[str, Tensor], slots: Tensor, measurement: Tensor) -> None:
        """Fuse one measurement (K,C) probabilities into the voxels `slots` (K,) (unique)."""
        log_z = measurement.to(torch.float32).clamp_min(math.exp(self.log_floor)).log()
        post = self.log_posterior({k: v[slots] for k, v in state.items()}) + log_z
        post = post - torch.logsumexp(post, dim=1, keepdim=True)
        post = post.clamp_min(self.log_floor)
        post = post - torch.logsumexp(post, dim=1, keepdim=True)
        if self.top_k is None:
            state["log_probs"][slots] = post.to(self._store)
            return
        top, classes = post.topk(self.top_k, dim=1)
        rest_mass = (1 - top.exp().sum(dim=1)).clamp_min(0) / (self.num_classes - self.top_k)
        # the rest is floored at the next update; never above the last class kept
        log_rest = rest_mass.clamp_min(torch.finfo(torch.float32).tiny).log().clamp_max(top[:, -1])
        state["classes"][slots] = classes.to(self._ids)
        state["log_probs"][slots] = top.to(self._store)
        state["log_rest"][slots] = log_rest.to(self._store)

    def probabilities(self, state: dict[str, Tensor]) -> Tensor:
        """(M,C) float32, normalised (top_k: the rest mass spread evenly)."""
        post = self.log_posterior(state)
        return (post - torch.logsumexp(post, dim=1, keepdim=True)).exp()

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
