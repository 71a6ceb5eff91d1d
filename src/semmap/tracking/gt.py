"""poses=gt: the dataset's own camera-to-world poses."""

from __future__ import annotations

import torch

from semmap.tracking.source import PoseSource


class GroundTruthPoses(PoseSource):
    """Each frame's T_wc as the dataset gives it (None where the dataset has none)."""

    name = "gt"

    def _poses(self, frames):
        for frame in frames:
            yield None if frame.T_wc is None else frame.T_wc.to(torch.float64)
