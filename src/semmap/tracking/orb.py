"""poses=orb: a feature-based RGB-D tracking front end on OpenCV ORB, keeping map points and their observations.

Per frame: ORB keypoints (adaptive FAST threshold) with the depth at each; the map points of the recent
keyframes are projected with the constant-velocity prediction and matched to keypoints nearby by Hamming
distance; PnP with RANSAC (cv2.solvePnPRansac) on those 2D-3D matches gives the pose, which a robust
Gauss-Newton over pixel and depth residuals refines; a second, tighter projection search adds matches and the
pose is refined again. A keyframe is made when the tracked points drop below a fraction of the last keyframe's
or the camera moved enough; it adds an observation (keyframe, keypoint, pixel) to every tracked map point,
fuses its depth into the point's position (inverse-variance mean) and creates new map points from the depth of
its unmatched keypoints. Points not re-observed soon after creation are culled. A frame with too few inliers
is lost: it is relocalised by descriptor matching against the segment's map points and PnP-RANSAC without a
prior; if that fails it gets no pose, and after `max_lost` lost frames in a row a new segment (a fresh map)
starts. Everything is counted in `info`.

All of that state lives in an OrbStream (`OrbTracker.open()`), one per pass, so a SLAM loop can track a frame,
map it, and track the next: `T_wc = session.step(frame)`, then `session.observations` are the map points seen
in that frame (ids, keypoint, pixel), and `session.finish()` the PoseTrack that `run` returns.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch
from scipy.spatial import cKDTree

from semmap.errors import ConfigError
from semmap.geometry.projection import project_points, transform_points, unproject_uv
from semmap.geometry.se3 import invert as invert_pose, rotation_angle
from semmap.tracking.features import FrameFeatures, OrbExtractor, to_gray
from semmap.tracking.map import MapStore
from semmap.tracking.pose import pnp_ransac, refine_pose
from semmap.tracking.source import FrameObservations, PoseSource, PoseStream, PoseTrack

log = logging.getLogger(__name__)
ANCHORS = ("gt", "identity")


@dataclass
class Keyframe:
    frame: int  # index in the tracked sequence
    T_wc: np.ndarray
    points: np.ndarray  # map point ids it observes
    uv: np.ndarray  # (K,2) all its keypoints
    reference: int | None = None  # inliers of the first frame tracked after it: the keyframe test's reference


@dataclass
class Segment:
    """One continuous piece of tracking with its own map points (within the shared store) and keyframes."""

    index: int
    scene: str
    keyframes: list[Keyframe] = field(default_factory=list)
    local: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    T_cw_last: np.ndarray | None = None
    T_cw_prev: np.ndarray | None = None
    since_keyframe: int = 0
    consecutive_lost: int = 0


def invert(T: np.ndarray) -> np.ndarray:
    """The inverse of a rigid transform (4,4) float64 numpy: geometry's invert."""
    return invert_pose(torch.from_numpy(np.asarray(T, dtype=np.float64))).numpy()


def _project(T_cw: np.ndarray, points_w: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (M,3) -> pixels (M,2) and camera depth z (M,), float64 numpy: geometry's projection."""
    points_c = transform_points(torch.from_numpy(T_cw), torch.from_numpy(points_w))
    uv, z = project_points(points_c, torch.from_numpy(K))
    return uv.numpy(), z.numpy()


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bitwise Hamming distances between descriptor arrays (...,32) uint8 -> (...) int32."""
    return np.bitwise_count(a ^ b).sum(-1, dtype=np.int32)


class OrbTracker(PoseSource):
    """ORB RGB-D front end. Numbers only; see the module docstring for what each stage does."""

    name = "orb"
    provides = frozenset({"keypoints"})  # map points with their keypoint observations (the multi-view map's input)

    def __init__(self, extractor: OrbExtractor | None = None, min_depth: float = 0.1, max_depth: float = 8.0,
                 depth_sigma: tuple[float, float] = (0.002, 0.003), search_radius: float = 15.0,
                 refine_radius: float = 4.0, max_hamming: int = 64, ratio: float = 0.9, ransac_threshold: float = 4.0,
                 ransac_iterations: int = 100, min_inliers: int = 30, relocalise_min_inliers: int = 50,
                 keyframe_ratio: float = 0.9, keyframe_translation: float = 0.05, keyframe_rotation_deg: float = 5.0,
                 keyframe_max_gap: int = 10, local_keyframes: int = 8, min_init_points: int = 100,
                 cull_min_found_ratio: float = 0.25, cull_min_observations: int = 2, max_lost: int = 5,
                 anchor: str = "gt"):
        if anchor not in ANCHORS:
            raise ConfigError(f"poses.anchor must be one of {', '.join(ANCHORS)}, got {anchor!r}")
        self.extractor = extractor or OrbExtractor()
        self.min_depth, self.max_depth = float(min_depth), float(max_depth)
        self.depth_sigma = tuple(float(v) for v in depth_sigma)
        self.search_radius, self.refine_radius = float(search_radius), float(refine_radius)
        self.max_hamming, self.ratio = int(max_hamming), float(ratio)
        self.ransac_threshold, self.ransac_iterations = float(ransac_threshold), int(ransac_iterations)
        self.min_inliers, self.relocalise_min_inliers = int(min_inliers), int(relocalise_min_inliers)
        self.keyframe_ratio, self.keyframe_translation = float(keyframe_ratio), float(keyframe_translation)
        self.keyframe_rotation = math.radians(float(keyframe_rotation_deg))
        self.keyframe_max_gap, self.local_keyframes = int(keyframe_max_gap), int(local_keyframes)
        self.min_init_points = int(min_init_points)
        self.cull_min_found_ratio, self.cull_min_observations = float(cull_min_found_ratio), int(cull_min_observations)
        self.max_lost, self.anchor = int(max_lost), anchor

    def open(self, frames=None) -> "OrbStream":
        """A new tracking session (its own map, keyframes, segments and counts); `frames` is not needed."""
        return OrbStream(self)


class OrbStream(PoseStream):
    """One ORB tracking session: `step(frame)` tracks one frame against the session's map and returns its pose.

    State (all of it lives here, none on the OrbTracker, so sessions do not share anything):
        store       MapStore of every map point made so far (ids are stable: FrameObservations.point_ids)
        segments    list of Segment (keyframes, local map, motion model) in order; `segment` the current one
        observations  FrameObservations of the frame just stepped (see tracking/source.py); M = 0 when lost
    `keyframes` and `map_points()` give the keyframes and the map so far; `finish()` the PoseTrack.
    """

    def __init__(self, tracker: OrbTracker):
        super().__init__(tracker)
        self.tracker = tracker
        self.extractor = copy.copy(tracker.extractor)  # its adaptive FAST threshold is per session
        self.extractor.reset()
        self.store = MapStore()
        self.segments: list[Segment] = []
        self.segment: Segment | None = None
        self.frame_segment: list[int] = []
        self.counts = {"lost": 0, "relocalised": 0, "restarts": 0, "init_failed": 0, "lost_frames": []}
        self.inliers: list[int] = []
        self.features: list[int] = []
        self.thresholds: list[int] = []
        self.seconds = 0.0
        self._why = ""
        self._seen = (np.zeros(0, np.int64), np.zeros(0, np.int64), False)  # (point ids, keypoints, keyframe)

    # -- the pose-stream protocol --------------------------------------------------------------
    def _pose(self, index, frame):
        start = time.perf_counter()
        T_wc = self.track_frame(index, frame)
        self.seconds += time.perf_counter() - start
        return None if T_wc is None else torch.from_numpy(T_wc)

    def _segments(self) -> list[int]:
        return [s if T is not None else -1 for s, T in zip(self.frame_segment, self._poses)]

    def map_points(self):
        """The map so far: MapPoints of the living points."""
        return self.store.export()

    @property
    def keyframes(self) -> list[int]:
        """Frame indices of the keyframes so far."""
        return [kf.frame for seg in self.segments for kf in seg.keyframes]

    def _complete(self, track: PoseTrack) -> None:
        track.map_points = self.map_points()
        track.keyframes = self.keyframes
        track.keyframe_keypoints = {kf.frame: kf.uv for seg in self.segments for kf in seg.keyframes}
        n_obs = track.map_points.num_observations
        info = {**self.counts, "lost_frames": list(self.counts["lost_frames"])}
        info.update({
            "keyframes": len(track.keyframes), "map_points": len(track.map_points),
            "mean_observations": float(n_obs.mean()) if n_obs.size else 0.0,
            "observations": int(n_obs.sum()), "segments": len(self.segments),
            "tracking_seconds": self.seconds,
            "tracking_fps": len(track) / self.seconds if self.seconds > 0 else None,
            "mean_inliers": float(np.mean(self.inliers)) if self.inliers else 0.0,
            "mean_features": float(np.mean(self.features)) if self.features else 0.0,
            "min_fast_threshold_used": int(min(self.thresholds)) if self.thresholds else None,
        })
        track.info.update(info)
        if info["lost"]:
            log.warning("poses=orb: tracking was lost on %d frame(s) (no pose given); %d relocalised; %d segment(s)",
                        info["lost"], info["relocalised"], info["segments"])

    def _start_segment(self, scene: str) -> None:
        self.segment = Segment(len(self.segments), scene)
        self.segments.append(self.segment)

    def _observed(self, index: int, feats: FrameFeatures) -> FrameObservations:
        """The frame's observations of the map points still alive (from what `track_frame` left in _seen)."""
        ids, kps, keyframe = self._seen
        alive = self.store.alive[ids]
        ids, kps = ids[alive], kps[alive]
        return FrameObservations(index, ids.astype(np.int64), kps.astype(np.int64), feats.uv[kps].astype(np.float32),
                                 self.store.positions[ids].copy(), keyframe)

    # -- one frame ---------------------------------------------------------------------------------
    def track_frame(self, index: int, frame) -> np.ndarray | None:
        """T_wc (4,4) of frame `index`, or None when it cannot be tracked; sets `observations`."""
        none = np.zeros(0, np.int64)
        self._seen = (none, none, False)
        K = frame.K.numpy().astype(np.float64)
        depth = frame.depth[0].numpy()
        self._frame_size = (frame.height, frame.width)
        feats = self.extractor(to_gray(frame.rgb), depth, self.tracker.min_depth, self.tracker.max_depth)
        T_wc = self._track_frame(index, frame, feats, K)
        self.observations = self._observed(index, feats)
        return T_wc

    def _track_frame(self, index: int, frame, feats: FrameFeatures, K: np.ndarray) -> np.ndarray | None:
        self.features.append(len(feats))
        self.thresholds.append(feats.fast_threshold)
        seg = self.segment
        if seg is None or seg.scene != frame.scene:
            self._start_segment(frame.scene)
            seg = self.segment
        if not seg.keyframes:
            T_wc = self._initialise(index, frame, feats)
            self.frame_segment.append(seg.index)
            return T_wc
        T_cw, ids, kps = self._track(feats, K, seg)
        relocalised = False
        if T_cw is None:
            log.info("poses=orb: frame %d (%s) not tracked (%s; %d keypoints, FAST threshold %d); relocalising",
                     index, frame.frame_id, self._why, len(feats), feats.fast_threshold)
            T_cw, ids, kps = self._relocalise(feats, K, seg)
            relocalised = T_cw is not None
            self.counts["relocalised"] += int(relocalised)
        self.frame_segment.append(seg.index)
        if T_cw is None:
            self.counts["lost"] += 1
            self.counts["lost_frames"].append(index)
            seg.consecutive_lost += 1
            seg.T_cw_prev = None  # the velocity is stale: the next frame matches descriptors first
            if seg.consecutive_lost >= self.tracker.max_lost:
                log.warning("poses=orb: lost for %d frames at frame %d; starting a new segment (new map)",
                            seg.consecutive_lost, index)
                self.counts["restarts"] += 1
                self._start_segment(frame.scene)
            return None
        seg.consecutive_lost = 0
        self.inliers.append(int(ids.size))
        seg.T_cw_prev, seg.T_cw_last = (None if relocalised else seg.T_cw_last), T_cw
        seg.since_keyframe += 1
        T_wc = invert(T_cw)
        self._seen = (ids, kps, False)
        if self._need_keyframe(seg, T_wc, ids.size):
            self._insert_keyframe(index, frame, feats, K, T_wc, ids, kps)
        return T_wc

    def _initialise(self, index: int, frame, feats: FrameFeatures) -> np.ndarray | None:
        if int((feats.depth > 0).sum()) < self.tracker.min_init_points:
            self.counts["init_failed"] += 1
            self.counts["lost"] += 1
            self.counts["lost_frames"].append(index)
            return None
        if self.tracker.anchor == "gt" and frame.T_wc is not None:
            T_wc = frame.T_wc.numpy().astype(np.float64)
        else:
            T_wc = np.eye(4)
        seg = self.segment
        seg.T_cw_last, seg.T_cw_prev = invert(T_wc), None
        self._insert_keyframe(index, frame, feats, frame.K.numpy().astype(np.float64), T_wc,
                              np.zeros(0, np.int64), np.zeros(0, np.int64))
        return T_wc

    # -- matching ------------------------------------------------------------------------------------
    def _search(self, T_cw: np.ndarray, ids: np.ndarray, feats: FrameFeatures, tree: cKDTree, K: np.ndarray,
                size: tuple[int, int], radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project map points ids into the frame and match each to the best keypoint within radius.

        -> (matched point ids, keypoint indices, ids of the points that project inside the image).
        """
        h, w = size
        uv, z = _project(T_cw, self.store.positions[ids], K)
        inside = (z > self.tracker.min_depth) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        ids, uv = ids[inside], uv[inside]
        if ids.size == 0 or len(feats) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), ids
        k = min(8, len(feats))
        dist, cand = tree.query(uv, k=k, distance_upper_bound=radius)
        dist, cand = dist.reshape(len(ids), k), cand.reshape(len(ids), k)
        valid = cand < len(feats)
        cand_safe = np.where(valid, cand, 0)
        d = hamming(self.store.descriptors[ids][:, None, :], feats.descriptors[cand_safe])
        d = np.where(valid, d, 999)
        order = np.argsort(d, axis=1)
        best = np.take_along_axis(d, order[:, :1], 1)[:, 0]
        second = np.take_along_axis(d, order[:, 1:2], 1)[:, 0] if k > 1 else np.full(len(ids), 999)
        kp = np.take_along_axis(cand_safe, order[:, :1], 1)[:, 0]
        ok = (best <= self.tracker.max_hamming) & ((second >= 999) | (best < self.tracker.ratio * second))
        point_ids, kp, best = ids[ok], kp[ok], best[ok]
        # one map point per keypoint: the closest descriptor wins
        order = np.lexsort((best, kp))
        point_ids, kp = point_ids[order], kp[order]
        first = np.ones(kp.size, bool)
        first[1:] = kp[1:] != kp[:-1]
        return point_ids[first], kp[first], ids

    def _refine(self, T_cw, ids, kps, feats, K):
        points = self.store.positions[ids]
        inv_sigma = 1.0 / self.extractor.sigma[np.clip(feats.octave[kps], 0, len(self.extractor.sigma) - 1)]
        depth = feats.depth[kps].astype(np.float64)
        a, b = self.tracker.depth_sigma
        inv_sigma_depth = 1.0 / (a + b * depth ** 2)
        return refine_pose(T_cw, points, feats.uv[kps].astype(np.float64), K, inv_sigma, depth, inv_sigma_depth)

    def _track(self, feats: FrameFeatures, K: np.ndarray, seg: Segment):
        """Motion-model prediction, projection search, PnP-RANSAC, refinement, tighter search, refinement."""
        none = (None, None, None)
        if len(feats) < self.tracker.min_inliers or seg.local.size == 0:
            self._why = "too few keypoints"
            return none
        size = self._frame_size
        tree = cKDTree(feats.uv)
        if seg.T_cw_prev is None:  # no velocity yet (second frame, after relocalisation): match descriptors
            T_pred = seg.T_cw_last
            ids, kps = self._descriptor_matches(feats, seg.local)
        else:
            T_pred = seg.T_cw_last @ invert(seg.T_cw_prev) @ seg.T_cw_last
            ids, kps, _ = self._search(T_pred, seg.local, feats, tree, K, size, self.tracker.search_radius)
            if ids.size < 2 * self.tracker.min_inliers:  # fast motion: search wider
                ids, kps, _ = self._search(T_pred, seg.local, feats, tree, K, size, 2.5 * self.tracker.search_radius)
        T_cw, mask = pnp_ransac(self.store.positions[ids], feats.uv[kps], K, T_pred, self.tracker.ransac_threshold,
                                self.tracker.ransac_iterations, min_inliers=self.tracker.min_inliers // 2)
        if T_cw is None:
            self._why = f"PnP-RANSAC failed on {ids.size} matches"
            return none
        T_cw, inl, _ = self._refine(T_cw, ids[mask], kps[mask], feats, K)
        return self._finish_pose(T_cw, feats, tree, K, seg.local)

    def _finish_pose(self, T_cw, feats, tree, K, local):
        ids, kps, visible = self._search(T_cw, local, feats, tree, K, self._frame_size, self.tracker.refine_radius)
        if ids.size < self.tracker.min_inliers:
            self._why = f"{ids.size} matches after the first pose"
            return None, None, None
        T_cw, inl, _ = self._refine(T_cw, ids, kps, feats, K)
        if int(inl.sum()) < self.tracker.min_inliers:
            self._why = f"{int(inl.sum())} inliers of {ids.size} matches"
            return None, None, None
        self.store.visible[visible] += 1
        self.store.found[ids[inl]] += 1
        return T_cw, ids[inl], kps[inl]

    def _descriptor_matches(self, feats: FrameFeatures, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Brute-force Hamming matching of all keypoints to the candidate map points (ratio test 0.75)
        -> (point ids, keypoint indices)."""
        if candidates.size < 2 or len(feats) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(feats.descriptors, self.store.descriptors[candidates], k=2)
        good = [(m[0].queryIdx, m[0].trainIdx) for m in pairs
                if len(m) == 2 and m[0].distance <= self.tracker.max_hamming and m[0].distance < 0.75 * m[1].distance]
        if not good:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        good = np.array(good, dtype=np.int64)
        return candidates[good[:, 1]], good[:, 0]

    def _relocalise(self, feats: FrameFeatures, K: np.ndarray, seg: Segment):
        """Descriptor matching of the whole frame to the segment's map points, PnP-RANSAC without a prior."""
        none = (None, None, None)
        candidates = np.nonzero(self.store.alive[: self.store.n] & (self.store.segment[: self.store.n] == seg.index))[0]
        if candidates.size < self.tracker.relocalise_min_inliers or len(feats) < self.tracker.relocalise_min_inliers:
            return none
        ids, kps = self._descriptor_matches(feats, candidates)
        if ids.size < self.tracker.relocalise_min_inliers:
            return none
        T_cw, mask = pnp_ransac(self.store.positions[ids], feats.uv[kps], K, None, self.tracker.ransac_threshold,
                                300, 0.999, self.tracker.relocalise_min_inliers)
        if T_cw is None:
            return none
        T_cw, inl, _ = self._refine(T_cw, ids[mask], kps[mask], feats, K)
        if int(inl.sum()) < self.tracker.relocalise_min_inliers:
            return none
        # the local map around the keyframes that see most of the inliers
        hits = [np.isin(kf.points, ids[mask][inl]).sum() for kf in seg.keyframes]
        best = np.argsort(hits)[::-1][: self.tracker.local_keyframes]
        local = np.unique(np.concatenate([seg.keyframes[k].points for k in best]))
        local = local[self.store.alive[local]]
        tree = cKDTree(feats.uv)
        out = self._finish_pose(T_cw, feats, tree, K, local)
        if out[0] is None or out[1].size < self.tracker.relocalise_min_inliers:
            return none
        seg.local = local
        return out

    # -- keyframes and map points --------------------------------------------------------------------
    def _need_keyframe(self, seg: Segment, T_wc: np.ndarray, tracked: int) -> bool:
        last = seg.keyframes[-1]
        if seg.since_keyframe >= self.tracker.keyframe_max_gap:
            return True
        if last.reference is None:
            last.reference = tracked
        if tracked < self.tracker.keyframe_ratio * last.reference:
            return True
        rel = invert(last.T_wc) @ T_wc
        angle = float(rotation_angle(torch.from_numpy(rel[:3, :3])))
        cfg = self.tracker
        return float(np.linalg.norm(rel[:3, 3])) > cfg.keyframe_translation or angle > cfg.keyframe_rotation

    def _insert_keyframe(self, index: int, frame, feats: FrameFeatures, K: np.ndarray, T_wc: np.ndarray,
                         ids: np.ndarray, kps: np.ndarray) -> None:
        scene, rgb = frame.scene, frame.rgb
        seg = self.segment
        store = self.store
        ordinal = len(seg.keyframes)
        a, b = self.tracker.depth_sigma
        # tracked points: a new observation, the newest descriptor, and the depth fused into the position
        store.observe(ids, index, kps, feats.uv[kps])
        store.descriptors[ids] = feats.descriptors[kps]
        with_depth = feats.depth[kps] > 0
        if with_depth.any():
            k = kps[with_depth]
            store.fuse_positions(ids[with_depth], self._backproject(feats, k, K, T_wc),
                                 1.0 / (a + b * feats.depth[k].astype(np.float64) ** 2) ** 2)
        # new points from the depth of the unmatched keypoints
        free = np.ones(len(feats), bool)
        free[kps] = False
        new_kps = np.nonzero(free & (feats.depth > 0))[0]
        new_ids = store.add(self._backproject(feats, new_kps, K, T_wc),
                            1.0 / (a + b * feats.depth[new_kps].astype(np.float64) ** 2) ** 2,
                            feats.descriptors[new_kps], ordinal, scene, seg.index,
                            self._colors(rgb, feats.uv[new_kps]))
        store.observe(new_ids, index, new_kps, feats.uv[new_kps])
        seg.keyframes.append(Keyframe(index, T_wc, np.concatenate([ids, new_ids]), feats.uv.copy()))
        self._seen = (seg.keyframes[-1].points, np.concatenate([kps, new_kps]), True)
        seg.since_keyframe = 0
        self._cull(seg, ordinal)
        recent = seg.keyframes[-self.tracker.local_keyframes:]
        local = np.unique(np.concatenate([kf.points for kf in recent]))
        seg.local = local[store.alive[local]]

    @staticmethod
    def _colors(rgb, uv: np.ndarray) -> np.ndarray:
        """RGB (M,3) uint8 of rgb (3,H,W) at pixels uv (M,2)."""
        h, w = rgb.shape[-2:]
        u = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, w - 1)
        v = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, h - 1)
        return (rgb[:, v, u].T.numpy() * 255 + 0.5).clip(0, 255).astype(np.uint8)

    def _backproject(self, feats: FrameFeatures, kps: np.ndarray, K: np.ndarray, T_wc: np.ndarray) -> np.ndarray:
        """World points (M,3) float64 of keypoints kps at their measured depth: geometry's unprojection."""
        z = torch.from_numpy(feats.depth[kps].astype(np.float64))
        uv = torch.from_numpy(feats.uv[kps].astype(np.float64))
        points_c = unproject_uv(uv, z, torch.from_numpy(np.asarray(K, dtype=np.float64)))
        return transform_points(torch.from_numpy(np.asarray(T_wc, dtype=np.float64)), points_c).numpy()

    def _cull(self, seg: Segment, ordinal: int) -> None:
        """Points of this segment made in the last few keyframes that are rarely found, or not re-observed."""
        store = self.store
        n = store.n
        mine = (store.segment[:n] == seg.index) & store.alive[:n]
        recent = mine & (store.created[:n] < ordinal) & (store.created[:n] >= ordinal - 3)
        ratio = store.found[:n] / np.maximum(store.visible[:n], 1)
        bad = recent & ((ratio < self.tracker.cull_min_found_ratio) |
                        ((store.created[:n] <= ordinal - 2) & (store.n_obs[:n] < self.tracker.cull_min_observations)))
        store.kill(np.nonzero(bad)[0])

