"""The multi-view map over tracked map points: each point aggregates the predictions of the keypoints that
observe it, by product of experts (in log space), and for comparison by mean and by majority vote."""

from __future__ import annotations

import torch
from torch import Tensor

from semmap.mapping.probabilities import majority_vote, predicted_labels, product_of_experts, segment_mean


class MultiViewMap:
    """Map points (P,3) with the class probabilities of their observations.

    add(point (K,), probs (K,C), gt (K,)) records K observations (gt: the ground-truth class at the keypoint,
    0 if unknown); aggregate() gives per point the product of experts, the mean and the vote shares (P,C).
    """

    name = "multi_view"
    half_size = 0.0  # drawn as points

    def __init__(self, floor: float = 1e-6):
        self.floor = float(floor)
        self.positions = torch.empty(0, 3)
        self.colours = torch.empty(0, 3)
        self._obs: dict[str, list[Tensor]] = {"point": [], "probs": [], "gt": []}
        self._agg: dict[str, Tensor] | None = None

    def set_points(self, positions_w: Tensor, colours: Tensor | None = None) -> None:
        """The map points (P,3) world metres and their colours (P,3) in [0,1] (or None)."""
        self.positions = positions_w.to(torch.float32)
        self.colours = torch.zeros_like(self.positions) if colours is None else colours.to(torch.float32)
        self._agg = None

    def add(self, point: Tensor, probs: Tensor, gt: Tensor | None = None) -> None:
        self._obs["point"].append(point.to(torch.int64))
        self._obs["probs"].append(probs.to(torch.float32))
        self._obs["gt"].append(torch.zeros_like(point, dtype=torch.int64) if gt is None else gt.to(torch.int64))
        self._agg = None

    def observations(self) -> dict[str, Tensor]:
        """point (O,), probs (O,C), gt (O,) of every recorded observation."""
        C = self._obs["probs"][0].shape[1] if self._obs["probs"] else 0
        empty = {"point": torch.empty(0, dtype=torch.int64), "probs": torch.empty(0, C),
                 "gt": torch.empty(0, dtype=torch.int64)}
        return {k: torch.cat(v) if v else empty[k] for k, v in self._obs.items()}

    def aggregate(self) -> dict[str, Tensor]:
        """observed (P,) bool, count (P,), poe / mean / vote (P,C) probabilities (zero rows for unobserved)."""
        if self._agg is None:
            obs = self.observations()
            P = self.positions.shape[0]
            count = torch.bincount(obs["point"], minlength=P)
            C = obs["probs"].shape[1]
            if obs["point"].numel():
                poe = product_of_experts(obs["probs"], obs["point"], P, self.floor)
                mean = segment_mean(obs["probs"], obs["point"], P)
                vote = majority_vote(obs["probs"], obs["point"], P)
            else:
                poe = mean = vote = torch.zeros(P, C)
            observed = count > 0
            poe = torch.where(observed[:, None], poe, torch.zeros_like(poe))
            self._agg = {"observed": observed, "count": count, "poe": poe, "mean": mean, "vote": vote}
        return self._agg

    def __len__(self) -> int:
        return int(self.aggregate()["observed"].sum())

    def nbytes(self) -> int:
        """Positions, colours and the fused probabilities of the observed points."""
        n, C = len(self), (self._obs["probs"][0].shape[1] if self._obs["probs"] else 0)
        return n * (3 * 4 + 3 + 4 * C)

    def elements(self) -> dict[str, Tensor]:
        """Observed map points: centres (M,3), label (M,) by product of experts, confidence, colour (M,3)."""
        agg = self.aggregate()
        keep = agg["observed"]
        poe = agg["poe"][keep]
        label = predicted_labels(poe) if poe.numel() else torch.empty(0, dtype=torch.int64)
        conf = poe.gather(1, label[:, None])[:, 0] if poe.numel() else torch.empty(0)
        return {"centres": self.positions[keep], "label": label, "confidence": conf, "colour": self.colours[keep]}
