"""Measuring settings through the real pipeline: the segmenter (and CRF) on each frame's prediction grid, single-view
maps built with build_maps and scored with score_maps. Nothing is written or printed."""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from semmap.classes import NUM_CLASSES, UNLABELLED
from semmap.errors import DataError
from semmap.evaluation.maps import Score2D
from semmap.mapping.frames import prediction_grid
from semmap.mapping.single_view import SingleViewMap
from semmap.pipeline import GridSettings, Observer, View, build_maps, evenly, score_maps, select_frames
from semmap.tuning.accuracy import AccuracySample
from semmap.tuning.space import Setting, sample_rng
from semmap.tuning.timing import TimingSample
from semmap.types import LabelPrediction, RGBDFrame

MOBILENET = "mobilenet_rgbd"


def check_mobilenet(meta: dict, path: str | Path, width: float, key: str) -> None:
    """Refuse a checkpoint that is not our RGB-D MobileNet of the width its key states."""
    arch = meta.get("arch")
    have = (meta.get("kwargs") or {}).get("width_mult")
    if arch != MOBILENET:
        raise DataError(path, f"is a {arch}, not a MobileNet: {key} must be a {MOBILENET} checkpoint of width {width:g}")
    if have is None or not math.isclose(float(have), width):
        raise DataError(path, f"is a MobileNet of width {have}, not {width:g} as {key} states")


class LabelSources:
    """The segmenter label source of each (w, I): make(ckpt_path, iterations) -> a SegmenterLabels-like source
    with `last_ms` {'net', 'crf'}; built once per cell and kept."""

    def __init__(self, checkpoints: dict[float, str], make: Callable[[str, int], Callable]):
        self.checkpoints, self.make = dict(checkpoints), make
        self._sources: dict = {}

    def __call__(self, w: float, iterations: int):
        key = (float(w), int(iterations))
        if key not in self._sources:
            self._sources[key] = self.make(self.checkpoints[float(w)], int(iterations))
        return self._sources[key]


class FramePool:
    """Frames of the tuning scenes, drawn at random: (scene, index) pairs, loaded on demand.

    Frames without a ground-truth pose or labels are passed over (they cannot be scored)."""

    def __init__(self, dataset, scenes: list[str]):
        self.sequences = {scene: dataset.select_scenes([scene]) for scene in scenes}
        self.items = [(scene, i) for scene, seq in self.sequences.items() for i in range(len(seq))]
        if not self.items:
            raise DataError("the tuning scenes", f"hold no frames ({', '.join(scenes) or 'no scenes'})")

    def draw(self, rng: np.random.Generator, count: int) -> list[RGBDFrame]:
        """Up to `count` distinct usable frames at random (fewer only if the pool runs out)."""
        order = rng.permutation(len(self.items))
        out = []
        for k in order:
            scene, i = self.items[int(k)]
            frame = self.sequences[scene][i]
            if frame.T_wc is not None and frame.label is not None:
                out.append(frame)
                if len(out) == count:
                    break
        return out


def grid_settings(setting: Setting, min_depth: float, max_depth: float) -> GridSettings:
    return GridSettings(setting.c, setting.r, min_depth, max_depth)


def single_view_map(frames: list[RGBDFrame], poses: list, source, grid: GridSettings) -> tuple[SingleViewMap,
                                                                                                list[dict]]:
    """The single-view map of frames (one scene) with their poses, built as task=maps builds it, and the label
    source's last_ms of each frame (its network and CRF times, between the map's own work as in a real run)."""
    observer = Observer(source, grid, getattr(getattr(source, "classes", None), "num_classes", NUM_CLASSES))
    times: list[dict] = []

    def observations():
        for k, (frame, T) in enumerate(zip(frames, poses)):
            obs = observer.observe(frame, T, k)
            times.append(dict(getattr(source, "last_ms", {}) or {}))
            yield obs

    m = SingleViewMap(keep_probs=False)
    build_maps(observations(), {"single_view": m})
    return m, times


def single_view_score(frames: list[RGBDFrame], poses: list, source, grid: GridSettings,
                      eval_indices: list[int] | None = None) -> tuple[list[Score2D], int, list[dict]]:
    """Build the single-view map of frames (one scene) and score it in their views (or in the views of
    frames[eval_indices]): (one score per view, points, the label source's last_ms per frame)."""
    m, times = single_view_map(frames, poses, source, grid)
    maps = {"single_view": m}
    chosen = range(len(frames)) if eval_indices is None else eval_indices
    scores = [score_maps(maps, [View.of(frames[k], poses[k])], [], None)["single_view"].inference for k in chosen]
    return scores, len(maps["single_view"]), times


def pooled(scores: list[Score2D]) -> Score2D:
    total = Score2D()
    for s in scores:
        total = total.merge(s)
    return total


def jackknife_se(scores: list[Score2D], key: str) -> float:
    """Standard error of a pooled metric over views (delete-one-view jackknife); NaN with fewer than two views."""
    n = len(scores)
    if n < 2:
        return math.nan
    total = pooled(scores)
    values = []
    for s in scores:
        values.append(total.minus(s).metrics()[key])
    v = np.array([x for x in values if math.isfinite(x)])
    return float(math.sqrt((v.size - 1) / v.size * ((v - v.mean()) ** 2).sum())) if v.size > 1 else math.nan


def accuracy_sample(index: int, setting: Setting, frames: list[RGBDFrame], source, min_depth: float,
                    max_depth: float) -> AccuracySample:
    """The overall and per-class accuracy of the single-view map of `frames` (one map per scene, ground-truth poses)
    rendered into the same frames (the paper's single-view accuracy)."""
    grid = grid_settings(setting, min_depth, max_depth)
    total, points = Score2D(), 0
    for scene in dict.fromkeys(f.scene for f in frames):
        mine = [f for f in frames if f.scene == scene]
        scores, n, _ = single_view_score(mine, [f.T_wc for f in mine], source, grid)
        total, points = total.merge(pooled(scores)), points + n
    m = total.metrics()
    return AccuracySample(index, setting, float(m["overall_acc"]), float(m["mean_class_acc"]),
                          [f"{f.scene}/{f.frame_id}" for f in frames], points)


def timing_sample(setting: Setting, frames: list[RGBDFrame], source, min_depth: float,
                  max_depth: float) -> TimingSample:
    """Network and CRF milliseconds of the setting: the median over new frames, each on its prediction grid, in a
    single-view map's build (the map's work between the calls, as in a real run), after one untimed call on the
    first frame (a run at one setting pays its shape's first-call costs once, not per frame)."""
    source(prediction_grid(frames[0], setting.c, setting.r))
    _, times = single_view_map(frames, [f.T_wc for f in frames], source, grid_settings(setting, min_depth, max_depth))
    return TimingSample(setting, float(statistics.median(t["net"] for t in times)),
                        float(statistics.median(t["crf"] for t in times)), len(frames))


def all_pixels(frame: RGBDFrame) -> LabelPrediction:
    """A label source that labels every pixel (as the segmenter does), uniform over the classes: for point counts."""
    probs = torch.full((NUM_CLASSES, frame.height, frame.width), 1.0 / (NUM_CLASSES - 1))
    probs[UNLABELLED] = 0.0
    return LabelPrediction(probs, torch.ones(frame.height, frame.width, dtype=torch.bool), None)


@dataclass
class SceneRun:
    """One scene through the real pipeline: its frames, track and the map settings that choose frames."""

    frames: object
    track: object
    keyframe_every: int
    max_jump_m: float
    max_jump_deg: float
    min_depth: float
    max_depth: float


def pipeline_run(run: SceneRun, setting: Setting, source, eval_frames: int | None = None) -> dict:
    """The single-view map of the whole scene at this setting (inference frames: every s-th keyframe), scored in
    its inference views (at most eval_frames, evenly spaced): accuracy with its standard error over the views
    (jackknife), points, median times per inference frame."""
    chosen = select_frames(run.track, run.max_jump_m, run.max_jump_deg, run.keyframe_every, setting.s)
    frames = [run.frames[i] for i in chosen.inference]
    poses = [run.track.T_wc[i] for i in chosen.inference]
    evaluated = evenly(list(range(len(frames))), eval_frames)
    scores, points, times = single_view_score(frames, poses, source, grid_settings(setting, run.min_depth,
                                                                                   run.max_depth), evaluated)
    m = pooled(scores).metrics()
    med = lambda key: float(statistics.median(t.get(key, 0.0) for t in times)) if times else math.nan  # noqa: E731
    total = [t.get("net", 0.0) + t.get("crf", 0.0) for t in times]
    return {"overall_acc": float(m["overall_acc"]), "class_acc": float(m["mean_class_acc"]),
            "overall_se": jackknife_se(scores, "overall_acc"), "class_se": jackknife_se(scores, "mean_class_acc"),
            "points": points,
            "keyframes": len(chosen.keyframes), "inference_frames": len(frames), "evaluated_frames": len(evaluated),
            "net_ms": med("net"), "crf_ms": med("crf"),
            "ms": float(statistics.median(total)) if total else math.nan}


def density_run(run: SceneRun, setting: Setting) -> dict:
    """The single-view map's point count over the whole scene at (r, c, s), every pixel labelled."""
    chosen = select_frames(run.track, run.max_jump_m, run.max_jump_deg, run.keyframe_every, setting.s)
    observer = Observer(all_pixels, grid_settings(setting, run.min_depth, run.max_depth), NUM_CLASSES)
    maps = {"single_view": SingleViewMap(keep_probs=False)}
    build_maps((observer.observe(run.frames[i], run.track.T_wc[i], i) for i in chosen.inference), maps)
    return {"points": len(maps["single_view"]), "keyframes": len(chosen.keyframes),
            "inference_frames": len(chosen.inference)}


def density_setting(index: int, max_skip: int, seed: int) -> Setting:
    """Density check `index`: r and c at random, s uniform in 1..max_skip (w and I do not change point counts)."""
    from semmap.tuning.space import sample_rc

    rng = sample_rng(seed, index, "density")
    r, c = sample_rc(rng)
    return Setting(0.0, r, c, int(rng.integers(1, max_skip + 1)), 0)
