"""poses=gt: the dataset's own camera-to-world poses."""

from __future__ import annotations

import torch

from semmap.tracking.source import PoseSource, PoseStream


class GroundTruthStream(PoseStream):
    """Each frame's own T_wc as float64 (None where the dataset has none)."""

    def _pose(self, index, frame):
        return None if frame.T_wc is None else frame.T_wc.to(torch.float64)


class GroundTruthPoses(PoseSource):
    """Each frame's T_wc as the dataset gives it (None where the dataset has none)."""

    name = "gt"

    def open(self, frames=None) -> GroundTruthStream:
        return GroundTruthStream(self)
