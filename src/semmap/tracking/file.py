"""poses=file: camera poses from a trajectory file (TUM, 4x4 rows, KITTI, Redwood .log), e.g. ORB-SLAM2's.

Frames are associated to poses by timestamp within `max_dt` (TUM files), or by frame index where the format has
no timestamps: the index of a frame is round(timestamp * fps), as every loader here stamps frames native
index / 30 s, so subsampled sequences (every_n) still find their poses. 4x4 rows and KITTI hold one pose per
frame (row = index); Redwood .log stores each pose's frame id, which is looked up (ids may have gaps). Frames
without a pose get None and are counted; none is guessed. `align` (sim3 | se3 | none) maps the file's poses
onto the frames' ground truth; it is fitted per scene on the whole sequence when the session is opened
(`open(frames)`), then each step gives its aligned pose at once.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from semmap.errors import ConfigError, DataError
from semmap.formats.trajectory import (FORMATS, STAMPED_FORMATS, detect_format, nearest_indices, read_redwood_log,
                                       read_trajectory)
from semmap.geometry.alignment import DegenerateAlignment, apply_similarity, umeyama
from semmap.tracking.source import PoseSource, PoseStream, PoseTrack
from semmap.types import Trajectory

log = logging.getLogger(__name__)
ALIGNMENTS = ("sim3", "se3", "none")


def _positive(key: str, value) -> float:
    """A positive number from the config, or a ConfigError naming the key."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{key} must be a positive number, got {value!r}") from None
    if not number > 0:
        raise ConfigError(f"{key} must be positive, got {value!r}")
    return number


class TrajectoryFilePoses(PoseSource):
    """Poses read from `path` (a '{scene}' in it is replaced by each frame's scene name)."""

    name = "file"

    def __init__(self, path: str | None = None, format: str | None = None, max_dt: float = 0.02,
                 align: str = "none", fps: float = 30.0):
        if format is not None and format not in FORMATS:
            raise ConfigError(f"poses.format must be one of {', '.join(FORMATS)} or null, got {format!r}")
        if align not in ALIGNMENTS:
            raise ConfigError(f"poses.align must be one of {', '.join(ALIGNMENTS)}, got {align!r}")
        max_dt, fps = _positive("poses.max_dt", max_dt), _positive("poses.fps", fps)
        self.path, self.format, self.max_dt, self.align, self.fps = path, format, max_dt, align, fps
        self._cache: dict[str, tuple[Trajectory, str]] = {}
        self._rows: dict[str, dict[int, int]] = {}  # Redwood .log: frame id -> row, per file

    def file_for(self, scene: str) -> Path:
        if self.path is None:
            raise ConfigError("poses.path must be set for poses=file, e.g. poses.path=CameraTrajectory.txt")
        return Path(str(self.path).replace("{scene}", scene))

    def trajectory_for(self, scene: str) -> tuple[Trajectory, str]:
        path = self.file_for(scene)
        key = str(path)
        if key not in self._cache:
            fmt = self.format or detect_format(path)
            if fmt == "redwood":
                ids, traj = read_redwood_log(path, fps=self.fps)
                self._rows[key] = {i: row for row, i in enumerate(ids)}  # a repeated id keeps its last pose
            else:
                traj = read_trajectory(path, fmt, self.fps)
            self._cache[key] = (traj, fmt)
        return self._cache[key]

    def lookup(self, scene: str, timestamp: float) -> torch.Tensor | None:
        """The file's pose for a frame (before alignment), or None."""
        traj, fmt = self.trajectory_for(scene)
        if fmt in STAMPED_FORMATS:
            k = int(nearest_indices(np.array([timestamp]), traj.timestamps.numpy(), self.max_dt)[0])
        else:
            index = int(round(timestamp * self.fps))
            rows = self._rows.get(str(self.file_for(scene)))
            if abs(timestamp * self.fps - index) >= 1e-3:
                k = -1
            elif rows is not None:  # Redwood .log: by the stored frame id
                k = rows.get(index, -1)
            else:  # 4x4 rows, KITTI: one pose per frame, row = index
                k = index if 0 <= index < len(traj) else -1
        if k < 0:
            return None
        T = traj.T_wc[k]
        return T if bool(torch.isfinite(T).all()) else None

    def open(self, frames=None) -> "TrajectoryFileStream":
        """A session; with align (sim3 | se3) `frames` must be the whole sequence: the alignment of each scene
        is fitted on it (file pose, ground truth) before the first step. Reading a dataset here loads it; `run`
        reads it once."""
        if self.align == "none":
            return TrajectoryFileStream(self, {})
        if frames is None:
            raise ConfigError(f"poses.align={self.align} needs the whole sequence first: open(frames)")
        return TrajectoryFileStream(self, self._fit_alignments(frames))

    def run(self, frames, progress: bool = False) -> PoseTrack:
        if self.align != "none":  # the alignment reads every frame first: read them once
            frames = list(tqdm(frames, desc=f"poses ({self.name}): reading frames", unit="frame",
                               disable=not progress, leave=False))
        return super().run(frames, progress)

    def _fit_alignments(self, frames) -> dict[str, tuple]:  # scene -> (R, t, s, pairs)
        """(R, t, s) per scene mapping the file's poses onto the frames' ground truth."""
        meta = [(f.scene, f.timestamp, f.T_wc) for f in frames]
        found = [self.lookup(scene, timestamp) for scene, timestamp, _ in meta]
        fitted = {}
        for scene in dict.fromkeys(m[0] for m in meta):
            idx = [i for i, m in enumerate(meta) if m[0] == scene]
            pairs = [i for i in idx if found[i] is not None and meta[i][2] is not None]
            if len(pairs) < 3:
                raise DataError(self.file_for(scene), f"poses.align={self.align} needs at least 3 frames with both "
                                                      f"a pose in the file and a ground-truth pose, found {len(pairs)}")
            est = torch.stack([found[i][:3, 3] for i in pairs])
            ref = torch.stack([meta[i][2][:3, 3].to(torch.float64) for i in pairs])
            try:
                R, t, s = umeyama(est, ref, with_scale=self.align == "sim3")
            except DegenerateAlignment as error:
                raise DataError(self.file_for(scene), f"cannot align to ground truth: {error}") from None
            fitted[scene] = (R, t, s, len(pairs))
        return fitted


class TrajectoryFileStream(PoseStream):
    """Poses looked up in the file by timestamp or frame index, one frame at a time; aligned per scene where the
    source aligns (the alignments were fitted when it was opened)."""

    def __init__(self, source: TrajectoryFilePoses, alignments: dict[str, tuple]):
        super().__init__(source)
        self.alignments = alignments  # scene -> (R (3,3), t (3,), s, pairs): this session's scenes only

    def _pose(self, index, frame):
        T = self.source.lookup(frame.scene, frame.timestamp)
        if T is None or self.source.align == "none":
            return T
        if frame.scene not in self.alignments:
            raise ValueError(f"poses=file: frame {frame.frame_id} of scene {frame.scene!r} is not in the sequence "
                             f"this session was opened with (align={self.source.align} fits each scene first)")
        R, t, s, _ = self.alignments[frame.scene]
        return apply_similarity(T[None], R, t, s)[0]

    def _complete(self, track: PoseTrack) -> None:
        source = self.source
        track.info["path"] = str(source.path)
        track.info["max_dt"] = source.max_dt
        track.info["align"] = source.align
        if self.alignments:
            track.info["alignment"] = {scene: {"R": R.tolist(), "t": t.tolist(), "s": s, "pairs": pairs}
                                       for scene, (R, t, s, pairs) in self.alignments.items()}
        if track.info["without_pose"]:
            log.warning("poses=file: %d of %d frame(s) have no pose in %s and are left out",
                        track.info["without_pose"], track.info["frames"], source.path)
        if track.info["with_pose"] == 0:
            raise DataError(source.file_for(track.scenes[0] if track.scenes else ""),
                            f"no frame found a pose in this file (timestamps within {source.max_dt} s"
                            f" or frame indices): do the file and the frames belong to the same sequence?")
