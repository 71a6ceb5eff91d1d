"""The pose-source interface: `run(frames) -> PoseTrack`, `stream(frames)` yields (index, T_wc or None)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator, Sequence

import torch
from torch import Tensor
from tqdm import tqdm

from semmap.types import RGBDFrame, Trajectory


@dataclass
class PoseTrack:
    """Per-frame poses of a sequence (None = no pose), the segments, and for ORB the keyframes and map points."""

    T_wc: list[Tensor | None]
    timestamps: Tensor  # (N,) float64
    scenes: list[str]
    frame_ids: list[str]
    segment: list[int]  # per frame, -1 without pose
    ground_truth: list[Tensor | None] = field(default_factory=list)  # the frames' own T_wc (for evaluation)
    info: dict = field(default_factory=dict)
    keyframes: list[int] = field(default_factory=list)
    keyframe_keypoints: dict = field(default_factory=dict)
    map_points: object | None = None  # tracking.map.MapPoints for the ORB front end

    def __len__(self) -> int:
        return len(self.T_wc)

    def has_pose(self, index: int) -> bool:
        return self.T_wc[index] is not None

    def valid_indices(self, scene: str | None = None) -> list[int]:
        return [i for i, T in enumerate(self.T_wc) if T is not None and (scene is None or self.scenes[i] == scene)]

    def trajectory(self, scene: str | None = None, segment: int | None = None) -> Trajectory:
        """The frames with a pose (of one scene / segment, or all) as a Trajectory."""
        idx = [i for i in self.valid_indices(scene) if segment is None or self.segment[i] == segment]
        return _trajectory(self.timestamps, self.T_wc, idx)

    def ground_truth_trajectory(self, scene: str | None = None) -> Trajectory:
        """The frames' own poses (of one scene, or all) where they have one."""
        idx = [i for i, T in enumerate(self.ground_truth)
               if T is not None and (scene is None or self.scenes[i] == scene)]
        return _trajectory(self.timestamps, self.ground_truth, idx)


def _trajectory(timestamps: Tensor, poses: list, idx: list[int]) -> Trajectory:
    if not idx:
        return Trajectory(torch.zeros(0, dtype=torch.float64), torch.zeros(0, 4, 4, dtype=torch.float64))
    return Trajectory(timestamps[idx], torch.stack([poses[i].to(torch.float64) for i in idx]))


class PoseSource:
    """Base of the pose sources: subclasses implement `_poses(frames)` yielding T_wc or None per frame."""

    name = "poses"

    def stream(self, frames: Sequence[RGBDFrame], progress: bool = False) -> Iterator[tuple[int, Tensor | None]]:
        """(index, T_wc (4,4) float64 or None) per frame, in order."""
        items = tqdm(frames, desc=f"poses ({self.name})", unit="frame", disable=not progress, leave=False)
        yield from enumerate(self._poses(items))

    def run(self, frames: Sequence[RGBDFrame], progress: bool = False) -> PoseTrack:
        """Poses for every frame, with counts in `info`."""
        self._meta = []
        poses = [T for _, T in self.stream(_Recording(frames, self._meta), progress)]
        timestamps = torch.tensor([m[0] for m in self._meta], dtype=torch.float64)
        track = PoseTrack(poses, timestamps, [m[1] for m in self._meta], [m[2] for m in self._meta],
                          self._segments(poses), [m[3] for m in self._meta])
        track.info = {"source": self.name, "frames": len(poses), "with_pose": sum(T is not None for T in poses),
                      "without_pose": sum(T is None for T in poses)}
        self._finish(track)
        return track

    # -- what subclasses provide ---------------------------------------------------------------
    def _poses(self, frames) -> Iterator[Tensor | None]:
        raise NotImplementedError

    def _segments(self, poses: list) -> list[int]:
        """Segment per frame: one per scene for sources that do not track."""
        names: dict[str, int] = {}
        return [-1 if T is None else names.setdefault(m[1], len(names)) for T, m in zip(poses, self._meta)]

    def _finish(self, track: PoseTrack) -> None:
        """Add source-specific results (keyframes, map points, counts) to the track."""


class _Recording:
    """Wraps a frame sequence and records (timestamp, scene, frame id) of every frame as it is read."""

    def __init__(self, frames, meta: list):
        self.frames, self.meta = frames, meta

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self):
        for frame in self.frames:
            self.meta.append((float(frame.timestamp), frame.scene, frame.frame_id, frame.T_wc))
            yield frame
