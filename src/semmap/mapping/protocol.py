"""The map protocol every semantic map implements, and the records it returns.

A map takes labelled observations one at a time (`integrate`), draws itself into any camera (`render`), lists
its elements for 3D evaluation, figures and export (`elements`), and tells its size (`nbytes`). Evaluation
scores every map through `render` alone, so a map that renders itself (a neural field) is scored exactly as
the point and voxel maps are.

Optional members a map may have (the pipeline uses them where present):
- `statistics() -> dict`: the map's own figures for the report (counts of points or voxels, ...), merged into
  its report block; numbers are summed (int) or averaged (float) over scenes;
- `needs: frozenset[str]`: inputs it cannot do without ("keypoints": map points of a tracking pose source);
  a map whose needs the run does not meet is left out with a warning.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import torch
from torch import Tensor

from semmap.mapping.render import render_index
from semmap.observation import Observation
from semmap.types import MapElements, Rendering  # the records a map returns (bottom layer: any map may build them)


@runtime_checkable
class SemanticMap(Protocol):
    def integrate(self, obs: Observation) -> None:
        """Take one labelled observation."""

    def render(self, K: Tensor, T_wc: Tensor, height: int, width: int, probabilities: bool = True) -> Rendering:
        """Draw the map into a camera of intrinsics K (3,3) at pose T_wc (4,4)."""

    def elements(self) -> MapElements:
        """The map's elements."""

    def nbytes(self) -> int:
        """Bytes the map holds in memory."""

    def export(self, folder: Path, name: str) -> list[Path]:
        """Write the map's files under folder as name.<ext>; returns them, its own format's file first."""


def render_elements(elements: MapElements, K: Tensor, T_wc: Tensor, height: int, width: int,
                    probabilities: bool = True) -> Rendering:
    """Z-buffered drawing of elements (points, or squares of their projected size) into a camera."""
    index, depth = render_index(elements.positions, K, T_wc, height, width, elements.size / 2)
    flat = index.reshape(-1)
    seen = flat >= 0
    labels = torch.zeros(height * width, dtype=torch.int64, device=flat.device)
    labels[seen] = elements.labels.long()[flat[seen]]
    probs = None
    if probabilities and elements.probs is not None:
        C = elements.probs.shape[1]
        probs = torch.zeros(height * width, C, dtype=torch.float32, device=flat.device)
        probs[seen] = elements.probs[flat[seen]].to(torch.float32)
        probs = probs.T.reshape(C, height, width)
    return Rendering(labels.reshape(height, width), probs, depth)
