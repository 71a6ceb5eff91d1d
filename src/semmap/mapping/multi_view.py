"""The multi-view map over tracked map points: each point aggregates the predictions of the keypoints that
observe it, by product of experts (in log space), and for comparison by mean and by majority vote."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from semmap.errors import ConfigError
from semmap.mapping.multi_view_stats import multiview_report
from semmap.mapping.probabilities import majority_vote, product_of_experts, segment_mean
from semmap.classes import PALETTE
from semmap.mapping.protocol import MapElements, Rendering, render_elements
from semmap.observation import Observation
from semmap.utils.probabilities import predicted_labels


class MultiViewMap:
    """Map points (P,3) with the class probabilities of their observations.

    add(point (K,), probs (K,C), gt (K,)) records K observations (gt: the ground-truth class at the keypoint,
    0 if unknown); aggregate() gives per point the product of experts, the mean and the vote shares (P,C).
    statistics() gives the report's figures of the map (the ORB-SLAM-CNN paper's Tables 3 and 4).
    """

    name = "multi_view"
    palette = PALETTE  # (K,3) uint8 class colours of its exports (task=maps sets the data's class set's)
    needs = frozenset({"keypoints"})  # the map points of a tracking pose source (poses=orb)

    def __init__(self, floor: float = 1e-6):
        self.floor = float(floor)
        self._points_from = None  # the tensor the positions were taken from
        self.pixel_confusion: Tensor | None = None
        self.positions = torch.empty(0, 3)
        self.colours = torch.empty(0, 3)
        self._obs: dict[str, list[Tensor]] = {"point": [], "probs": [], "gt": []}
        self._agg: dict[str, Tensor] | None = None

    def set_points(self, positions_w: Tensor, colours: Tensor | None = None) -> None:
        """The map points (P,3) world metres and their colours (P,3) in [0,1] (or None)."""
        self.positions = positions_w.to(torch.float32)
        self.colours = torch.zeros_like(self.positions) if colours is None else colours.to(torch.float32)
        self._agg = None

    def integrate(self, obs: Observation) -> None:
        """The keypoints of this frame that observe map points take the predictions at their pixels."""
        kp = obs.keypoints
        if kp is None:
            raise ConfigError("the multi-view map needs the keypoint observations of map points (poses=orb)")
        if kp.positions_w is not self._points_from:
            self.set_points(kp.positions_w, kp.colours)
            self._points_from = kp.positions_w
        if obs.confusion is not None:
            self.pixel_confusion = obs.confusion if self.pixel_confusion is None else self.pixel_confusion + obs.confusion
        if not kp.point.numel():
            return
        grid = obs.frame
        px, py = torch.round(kp.uv[:, 0]).long(), torch.round(kp.uv[:, 1]).long()
        inside = (px >= 0) & (px < grid.width) & (py >= 0) & (py < grid.height)
        px, py, point = px[inside], py[inside], kp.point[inside]
        has = obs.labelled[py, px]
        px, py, point = px[has], py[has], point[has]
        if not point.numel():
            return
        gt = grid.label[py, px] if grid.label is not None else None
        self.add(point, obs.probs[:, py, px].T, gt)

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

    def elements(self) -> MapElements:
        """Observed map points, labelled by product of experts."""
        agg = self.aggregate()
        keep = agg["observed"]
        poe = agg["poe"][keep]
        label = predicted_labels(poe) if poe.numel() else torch.empty(0, dtype=torch.int64)
        conf = poe.gather(1, label[:, None])[:, 0] if poe.numel() else torch.empty(0)
        return MapElements(self.positions[keep], label, conf, self.colours[keep], size=0.0, probs=poe)

    def render(self, K: Tensor, T_wc: Tensor, height: int, width: int, probabilities: bool = True) -> Rendering:
        return render_elements(self.elements(), K, T_wc, height, width, probabilities)

    def statistics(self) -> dict:
        """points, and the figures of Tables 3 and 4 (multi_view_stats.multiview_report)."""
        return {"points": len(self), **multiview_report(self.observations(), self.aggregate(), self.floor,
                                                        self.pixel_confusion)}

    def export(self, folder: Path, name: str) -> list[Path]:
        """name.ply: the observed map points in class colours."""
        from semmap.mapping.export import write_ply

        e = self.elements()
        return [write_ply(Path(folder) / f"{name}.ply", e.positions, e.labels, e.colours, e.confidence,
                          palette=self.palette)]
