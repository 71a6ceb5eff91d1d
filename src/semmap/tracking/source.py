"""The pose-source interface: `open()` a PoseStream, `step(frame)` one frame at a time, `finish()` the PoseTrack.

`stream(frames)` (index, T_wc or None per frame) and `run(frames) -> PoseTrack` are thin loops over a PoseStream.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator, Sequence

import numpy as np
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


@dataclass(frozen=True)
class FrameObservations:
    """The map points seen in the frame just stepped (M of them), for sources that keep map points (ORB).

    point_ids (M,) int64: the points' ids in the session; stable for the whole session (a point keeps its id until
        the end, culled or not) and the same ids as `MapPoints.ids` of the exported map, so a map built while
        streaming can join them with `finish().map_points`.
    keypoints (M,) int64: keypoint index within the frame (for a keyframe: into `keyframe_keypoints[frame]`).
    uv (M,2) float32: the keypoint's pixel (u, v) in this frame.
    positions_w (M,3) float64: the points' world positions after the step.
    keyframe: the frame became a keyframe; its observations are then also in `MapPoints` (obs_frame == index),
        points culled later aside. Other tracked frames give their inlier matches; a lost frame gives M = 0.
    Only points alive after the step are listed.
    """

    index: int
    point_ids: np.ndarray
    keypoints: np.ndarray
    uv: np.ndarray
    positions_w: np.ndarray
    keyframe: bool = False

    def __len__(self) -> int:
        return int(self.point_ids.shape[0])


class PoseStream:
    """One pass of a pose source over a sequence, frame by frame, holding all of the pass's state.

        session = source.open()              # (frames) where the source needs the whole sequence first
        T_wc = session.step(frame)           # (4,4) float64 camera-to-world of this frame at once, or None
        session.observations                 # FrameObservations of that frame, or None (no map points)
        track = session.finish()             # PoseTrack of every frame stepped, as `source.run` gives it

    Subclasses implement `_pose(index, frame)`, and may extend `_segments()` and `_complete(track)`.
    """

    def __init__(self, source: "PoseSource"):
        self.source = source
        self.index = 0  # frames stepped so far = the index the next frame gets
        self.observations: FrameObservations | None = None
        self._poses: list[Tensor | None] = []
        self._meta: list[tuple] = []  # (timestamp, scene, frame id, the frame's own T_wc) per frame

    def step(self, frame: RGBDFrame) -> Tensor | None:
        """The pose of the next frame: T_wc (4,4) float64, or None (no pose, never a guessed one)."""
        self._meta.append((float(frame.timestamp), frame.scene, frame.frame_id, frame.T_wc))
        T_wc = self._pose(self.index, frame)
        self._poses.append(T_wc)
        self.index += 1
        return T_wc

    def steps(self, frames: Sequence[RGBDFrame], progress: bool = False) -> Iterator[tuple[int, Tensor | None]]:
        """step() over frames -> (index, T_wc or None) per frame, in order."""
        items = tqdm(frames, desc=f"poses ({self.source.name})", unit="frame", disable=not progress, leave=False)
        for frame in items:
            index = self.index
            yield index, self.step(frame)

    def finish(self) -> PoseTrack:
        """The track of every frame stepped so far, with counts in `info`."""
        poses = list(self._poses)
        timestamps = torch.tensor([m[0] for m in self._meta], dtype=torch.float64)
        track = PoseTrack(poses, timestamps, [m[1] for m in self._meta], [m[2] for m in self._meta],
                          self._segments(), [m[3] for m in self._meta])
        track.info = {"source": self.source.name, "frames": len(poses),
                      "with_pose": sum(T is not None for T in poses), "without_pose": sum(T is None for T in poses)}
        self._complete(track)
        return track

    # -- what subclasses provide ---------------------------------------------------------------
    def _pose(self, index: int, frame: RGBDFrame) -> Tensor | None:
        raise NotImplementedError

    def _segments(self) -> list[int]:
        """Segment per frame: one per scene for sources that do not track."""
        names: dict[str, int] = {}
        return [-1 if T is None else names.setdefault(m[1], len(names)) for T, m in zip(self._poses, self._meta)]

    def _complete(self, track: PoseTrack) -> None:
        """Add source-specific results (keyframes, map points, counts) to the track."""


class PoseSource:
    """Base of the pose sources (settings only): `open()` gives a PoseStream that holds the state of one pass."""

    name = "poses"
    provides: frozenset = frozenset()  # what its tracks give beyond poses ("keypoints": map points and observations)

    def open(self, frames: Sequence[RGBDFrame] | None = None) -> PoseStream:
        """A new session. `frames`: the whole sequence, for sources that need it before the first pose
        (poses=file with align); the others ignore it."""
        raise NotImplementedError

    def stream(self, frames: Sequence[RGBDFrame], progress: bool = False) -> Iterator[tuple[int, Tensor | None]]:
        """(index, T_wc (4,4) float64 or None) per frame, in order, from a new session."""
        yield from self.open(frames).steps(frames, progress)

    def run(self, frames: Sequence[RGBDFrame], progress: bool = False) -> PoseTrack:
        """Poses for every frame, with counts in `info`: the stream of a new session, collected."""
        session = self.open(frames)
        for _ in session.steps(frames, progress):
            pass
        return session.finish()
