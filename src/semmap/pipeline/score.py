"""Score maps: each rendered into evaluation views against their ground-truth labels (2D), and its elements
matched against a labelled ground-truth cloud (3D). Pure: no files, no printing, no config."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterable

import torch
from torch import Tensor

from semmap.classes import UNLABELLED
from semmap.evaluation.maps import Score2D, score_3d, voxel_majority
from semmap.geometry.projection import unproject_pixels
from semmap.mapping.frames import depth_validity
from semmap.types import RGBDFrame


@dataclass
class View:
    """A camera to evaluate in: K (3,3), T_wc (4,4), the ground-truth labels (H,W) seen from it."""

    K: Tensor
    T_wc: Tensor
    label: Tensor

    @classmethod
    def of(cls, frame: RGBDFrame, T_wc: Tensor) -> "View":
        return cls(frame.K, T_wc, frame.label)


@dataclass
class MapScore:
    """One map's scores: 2D on the inference views and on the held-out views, and the 3D match."""

    inference: Score2D = field(default_factory=Score2D)
    heldout: Score2D = field(default_factory=Score2D)
    matched_3d: dict = field(default_factory=dict)


@dataclass(frozen=True)
class MatchSettings:
    """3D matching: each ground-truth point takes the nearest element within max(match_radius, element size);
    dense point maps are first thinned to one point per point_voxel."""

    match_radius: float = 0.04
    point_voxel: float = 0.01


def score_2d(maps: dict, views: Iterable[View], into: dict[str, Score2D]) -> None:
    """Render each map into each view and add the comparison with its labels to into[key]."""
    for view in views:
        if view.label is None:
            continue
        H, W = view.label.shape
        for key, m in maps.items():
            into[key].add(m.render(view.K, view.T_wc, H, W, probabilities=False).labels, view.label)


def match_3d(elements, cloud: tuple[Tensor, Tensor] | None, settings: MatchSettings) -> dict:
    """acc_3d, miou_3d, completeness_3d of a map's elements against the cloud (points (G,3), labels (G,))."""
    if cloud is None:
        return {"acc_3d": math.nan, "miou_3d": math.nan, "completeness_3d": math.nan}
    positions, labels = elements.positions, elements.labels
    if elements.dense and positions.shape[0]:
        positions, labels = voxel_majority(positions, labels, settings.point_voxel)
    return score_3d(positions, labels, cloud[0], cloud[1], max(settings.match_radius, elements.size))


def score_maps(maps: dict, inference_views: Iterable[View], heldout_views: Iterable[View],
               cloud: tuple[Tensor, Tensor] | None, settings: MatchSettings = MatchSettings(),
               progress: Callable[[Iterable, str], Iterable] | None = None) -> dict[str, MapScore]:
    """Scores of every map (report key -> map of the map protocol). progress(iterable, what) may wrap the
    views (a progress bar)."""
    wrap = progress or (lambda items, what: items)
    scores = {key: MapScore() for key in maps}
    score_2d(maps, wrap(inference_views, "inference frames"), {k: s.inference for k, s in scores.items()})
    score_2d(maps, wrap(heldout_views, "held-out frames"), {k: s.heldout for k, s in scores.items()})
    for key, m in maps.items():
        scores[key].matched_3d = match_3d(m.elements(), cloud, settings)
    return scores


def gt_cloud(frames, poses: list, every: int, voxel: float, min_depth: float,
             max_depth: float) -> tuple[Tensor, Tensor] | None:
    """The ground-truth labelled cloud of a scene from its labels and ground-truth poses (None where a frame
    has none), one point per voxel: points (G,3), labels (G,)."""
    pts, labs = [], []
    for i in range(0, len(frames), max(1, every)):
        T = poses[i] if poses else None
        frame = frames[i]
        if T is None or frame.label is None:
            continue
        valid, _ = depth_validity(frame.depth[0], min_depth, max_depth)
        valid &= frame.label != UNLABELLED
        p, pix = unproject_pixels(frame.depth[0], frame.K, T, valid)
        pts.append(p)
        labs.append(frame.label.reshape(-1).index_select(0, pix))
    if not pts:
        return None
    return voxel_majority(torch.cat(pts), torch.cat(labs), voxel)
