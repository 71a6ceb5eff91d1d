"""The single-view map: every valid, labelled pixel of every inference frame unprojected, no fusion."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from semmap.classes import PALETTE
from semmap.mapping.protocol import MapElements, Rendering, render_elements
from semmap.observation import Observation
from semmap.utils.probabilities import predicted_labels


class SingleViewMap:
    """A point cloud: positions (N,3) float32, arg-max labels (N,) uint8, their probability (N,) float16,
    the class probabilities (N,C) (float16 unless keep_probs is False) and colours (N,3) uint8.

    Its point count is the map density of the seed's density model (r^2 c^2 / s).
    """

    name = "single_view"
    palette = PALETTE  # (K,3) uint8 class colours of its exports (task=maps sets the data's class set's)

    def __init__(self, keep_probs: bool = True):
        self.keep_probs = bool(keep_probs)
        self._parts: dict[str, list[Tensor]] = {"points": [], "label": [], "confidence": [], "colour": [],
                                                "probs": []}
        self._cache: dict[str, Tensor] | None = None
        self._elements: MapElements | None = None

    def integrate(self, obs: Observation) -> None:
        """Every labelled pixel of the observation with valid depth becomes a point."""
        cloud = obs.unprojected()
        keep = cloud.labelled
        self.add(cloud.points_w[keep], cloud.probs[keep], cloud.rgb[keep])

    def add(self, points_w: Tensor, probs: Tensor, rgb: Tensor) -> None:
        """Append points (N,3) world metres with their probabilities (N,C) and colours (N,3) in [0,1]."""
        label = predicted_labels(probs)
        self._parts["points"].append(points_w.to(torch.float32))
        self._parts["label"].append(label.to(torch.uint8))
        self._parts["confidence"].append(probs.gather(1, label[:, None])[:, 0].to(torch.float16))
        self._parts["colour"].append((rgb.clamp(0, 1) * 255 + 0.5).to(torch.uint8))
        if self.keep_probs:
            self._parts["probs"].append(probs.to(torch.float16))
        self._cache = self._elements = None

    def arrays(self) -> dict[str, Tensor]:
        """The concatenated arrays: points, label, confidence, colour (and probs when kept)."""
        if self._cache is None:
            empty = {"points": torch.empty(0, 3), "label": torch.empty(0, dtype=torch.uint8),
                     "confidence": torch.empty(0, dtype=torch.float16), "colour": torch.empty(0, 3, dtype=torch.uint8)}
            self._cache = {k: torch.cat(parts) if parts else empty[k] for k, parts in self._parts.items()
                           if k in empty or parts}
            self._parts = {k: [self._cache[k]] if k in self._cache else [] for k in self._parts}
        return self._cache

    def __len__(self) -> int:
        return sum(p.shape[0] for p in self._parts["points"])

    def nbytes(self) -> int:
        return sum(t.numel() * t.element_size() for parts in self._parts.values() for t in parts)

    def elements(self) -> MapElements:
        """The points, with their class probabilities when kept; a dense cloud (thinned for 3D matching)."""
        if self._elements is None:
            a = self.arrays()
            self._elements = MapElements(a["points"], a["label"].long(), a["confidence"].float(),
                                         a["colour"].float() / 255.0, size=0.0, probs=a.get("probs"), dense=True)
        return self._elements

    def render(self, K: Tensor, T_wc: Tensor, height: int, width: int, probabilities: bool = True) -> Rendering:
        return render_elements(self.elements(), K, T_wc, height, width, probabilities)

    def statistics(self) -> dict:
        return {"points": len(self)}

    def export(self, folder: Path, name: str) -> list[Path]:
        """name.ply: the points in class colours, with labels, confidence and RGB."""
        from semmap.mapping.export import write_ply

        e = self.elements()
        return [write_ply(Path(folder) / f"{name}.ply", e.positions, e.labels, e.colours, e.confidence,
                          palette=self.palette)]
