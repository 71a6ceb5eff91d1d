"""Map points of the ORB front end: world position, descriptor, and the keyframe keypoints observing them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor


@dataclass
class MapPoints:
    """The exported map (see tracking/__init__.py): P points, O observations (keyframe, keypoint, pixel)."""

    positions_w: Tensor  # (P,3) float64
    descriptors: np.ndarray  # (P,32) uint8
    scene: list[str]  # (P,)
    segment: np.ndarray  # (P,) int64 tracking segment (its own world frame unless anchored)
    colors: np.ndarray  # (P,3) uint8 RGB at the keypoint that created it
    obs_point: np.ndarray  # (O,) int64 index into the points
    obs_frame: np.ndarray  # (O,) int64 keyframe's index in the tracked frame sequence
    obs_keypoint: np.ndarray  # (O,) int64 keypoint index within that keyframe
    obs_uv: np.ndarray  # (O,2) float32 pixel (u, v)
    ids: np.ndarray | None = None  # (P,) int64 each point's id while tracking (FrameObservations.point_ids)

    def __len__(self) -> int:
        return int(self.positions_w.shape[0])

    @property
    def num_observations(self) -> np.ndarray:
        """(P,) observations per point."""
        return np.bincount(self.obs_point, minlength=len(self)).astype(np.int64)

    def observations(self, point: int) -> list[tuple[int, int, tuple[float, float]]]:
        """[(keyframe frame index, keypoint index, (u, v)), ...] of one map point."""
        k = np.nonzero(self.obs_point == point)[0]
        return [(int(self.obs_frame[j]), int(self.obs_keypoint[j]), (float(self.obs_uv[j, 0]),
                 float(self.obs_uv[j, 1]))) for j in k]


class MapStore:
    """Growable arrays of map points while tracking; `export()` keeps the points still alive."""

    def __init__(self, capacity: int = 4096):
        self.n = 0
        self.positions = np.zeros((capacity, 3), np.float64)
        self.weights = np.zeros(capacity, np.float64)  # sum of inverse variances of the depth fixes averaged
        self.descriptors = np.zeros((capacity, 32), np.uint8)
        self.alive = np.zeros(capacity, bool)
        self.created = np.zeros(capacity, np.int64)  # keyframe ordinal of creation
        self.n_obs = np.zeros(capacity, np.int64)
        self.visible = np.zeros(capacity, np.int64)  # frames where it projected inside the image
        self.found = np.zeros(capacity, np.int64)  # frames where it was matched as an inlier
        self.segment = np.zeros(capacity, np.int64)
        self.colors = np.zeros((capacity, 3), np.uint8)
        self.scene: list[str] = []
        self._obs: list[tuple[np.ndarray, int, np.ndarray, np.ndarray]] = []  # (points, frame, keypoints, uv)

    def _grow(self, extra: int) -> None:
        need = self.n + extra
        if need <= self.positions.shape[0]:
            return
        cap = max(need, 2 * self.positions.shape[0])
        for name in ("positions", "weights", "descriptors", "alive", "created", "n_obs", "visible", "found",
                     "segment", "colors"):
            old = getattr(self, name)
            new = np.zeros((cap,) + old.shape[1:], old.dtype)
            new[: self.n] = old[: self.n]
            setattr(self, name, new)

    def add(self, positions_w: np.ndarray, weights: np.ndarray, descriptors: np.ndarray, keyframe: int,
            scene: str, segment: int = 0, colors: np.ndarray | None = None) -> np.ndarray:
        """New points (M,3) with their depth weights (M,), descriptors (M,32), colours (M,3) -> their ids (M,)."""
        m = positions_w.shape[0]
        self._grow(m)
        ids = np.arange(self.n, self.n + m)
        self.positions[ids] = positions_w
        self.weights[ids] = weights
        self.descriptors[ids] = descriptors
        self.alive[ids] = True
        self.created[ids] = keyframe
        self.visible[ids] = 1
        self.found[ids] = 1
        self.segment[ids] = segment
        if colors is not None:
            self.colors[ids] = colors
        self.scene.extend([scene] * m)
        self.n += m
        return ids

    def observe(self, ids: np.ndarray, frame: int, keypoints: np.ndarray, uv: np.ndarray) -> None:
        """Keyframe `frame` sees points ids (M,) as its keypoints (M,) at pixels uv (M,2)."""
        if ids.size:
            self._obs.append((ids.astype(np.int64), int(frame), keypoints.astype(np.int64), uv.astype(np.float32)))
            np.add.at(self.n_obs, ids, 1)

    def fuse_positions(self, ids: np.ndarray, positions_w: np.ndarray, weights: np.ndarray) -> None:
        """Inverse-variance running mean of the points' positions with new depth fixes (M,3), weights (M,)."""
        w0 = self.weights[ids]
        total = w0 + weights
        self.positions[ids] = (self.positions[ids] * w0[:, None] + positions_w * weights[:, None]) / total[:, None]
        self.weights[ids] = total

    def kill(self, ids: np.ndarray) -> None:
        self.alive[ids] = False

    def export(self) -> MapPoints:
        """The living points, renumbered 0..P-1, with their observations."""
        keep = np.nonzero(self.alive[: self.n])[0]
        new_id = np.full(self.n, -1, np.int64)
        new_id[keep] = np.arange(keep.size)
        parts = {"point": [], "frame": [], "keypoint": [], "uv": []}
        for ids, frame, keypoints, uv in self._obs:
            mapped = new_id[ids]
            ok = mapped >= 0
            parts["point"].append(mapped[ok])
            parts["frame"].append(np.full(int(ok.sum()), frame, np.int64))
            parts["keypoint"].append(keypoints[ok])
            parts["uv"].append(uv[ok])
        cat = lambda xs, shape, dtype: np.concatenate(xs) if xs else np.zeros(shape, dtype)  # noqa: E731
        return MapPoints(torch.from_numpy(self.positions[keep].copy()), self.descriptors[keep].copy(),
                         [self.scene[i] for i in keep], self.segment[keep].copy(),
                         self.colors[keep].copy(), cat(parts["point"], (0,), np.int64),
                         cat(parts["frame"], (0,), np.int64), cat(parts["keypoint"], (0,), np.int64),
                         cat(parts["uv"], (0, 2), np.float32), keep.astype(np.int64))
