"""poses=semslam: the Sem-SLAM tracker, which only evaluate.py task=semslam runs (it tracks against the field
that the same run maps)."""

from __future__ import annotations

from semmap.errors import ConfigError
from semmap.tracking.source import PoseSource


class FieldTrackerPoses(PoseSource):
    """A marker: the poses come from the online Sem-SLAM loop, so no other task can use it."""

    name = "semslam"

    def open(self, frames=None):
        raise ConfigError("poses=semslam tracks against the Sem-SLAM field, which only evaluate.py task=semslam "
                          "builds; use poses=gt, poses=file or poses=orb here")
