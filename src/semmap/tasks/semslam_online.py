"""One online Sem-SLAM run over a scene's frames (shared by task=semslam and task=semslam_ablation).

Frames are labelled as they arrive, brought to mapper.image_size, and stepped through OnlineSLAM; every
mapper.heldout_every-th frame is tracked but never mapped, and the field is scored on those frames afterwards.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import time
from dataclasses import dataclass, field as dc_field
from typing import Callable

import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from semmap.class_sets import SCANNET20, ClassSet, check_data_classes, configured_class_set
from semmap.classes import NUM_CLASSES
from semmap.errors import ConfigError, SemmapError
from semmap.evaluation.online_plot import FrameTimeline
from semmap.evaluation.trajectory import TrajectoryEvaluationError, compare_trajectories
from semmap.geometry.se3 import invert, rigid_problem
from semmap.neural.batch import FieldView
from semmap.neural.bounds import bounds_from_views, check_bounds
from semmap.neural.evaluate import ViewScores, resized_view, score_views
from semmap.neural.field import SemanticField
from semmap.neural.losses import LossWeights
from semmap.neural.online import FrameRecord, MappingSettings, OnlineSLAM
from semmap.neural.optimise import Sampling
from semmap.neural.tracking import TrackingSettings
from semmap.tasks.splits import dataset_for
from semmap.types import RGBDFrame, Trajectory

log = logging.getLogger(__name__)
FIXED_POSES = ("gt", "file", "orb")  # pose sources whose poses are taken as given (the tracker is bypassed)


def frame_view(frame: RGBDFrame, label_source, size: tuple[int, int], num_classes: int = NUM_CLASSES) -> FieldView:
    """The frame as the field sees it at size (H, W), its own pose kept for evaluation only."""
    if frame.depth is None or not bool((frame.depth > 0).any()):
        raise SemmapError(f"frame {frame.scene}/{frame.frame_id} has no depth: Sem-SLAM needs RGB-D frames")
    pred = label_source(frame)
    if pred.probs.shape[0] != num_classes:
        raise ConfigError(f"the label source gives {pred.probs.shape[0]} classes; the data has {num_classes}")
    T = frame.T_wc.to(torch.float32) if frame.T_wc is not None else torch.eye(4)
    view = FieldView(frame.rgb, frame.depth[0], pred.probs, pred.labelled, frame.intrinsics.K.to(torch.float32), T,
                     pred.features, frame.label, f"{frame.scene}/{frame.frame_id}")
    return resized_view(view, *size)


def first_pose(cfg: DictConfig, frame: RGBDFrame) -> torch.Tensor:
    """poses.first when given (a rigid 4x4), else the frame's own pose; a ConfigError when there is neither."""
    given = OmegaConf.select(cfg, "poses.first", default=None)
    if given is not None:
        try:
            T = torch.tensor(OmegaConf.to_container(given) if OmegaConf.is_config(given) else given,
                             dtype=torch.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"poses.first must be a 4x4 matrix [[...],[...],[...],[...]], got {given}") from None
        if T.shape != (4, 4) or rigid_problem(T) is not None:
            raise ConfigError(f"poses.first must be a rigid 4x4 camera-to-world matrix, got {T.tolist()}")
        return T.to(torch.float32)
    if frame.T_wc is None:
        raise ConfigError(f"the first frame {frame.scene}/{frame.frame_id} has no pose to start tracking from: give "
                          "poses.first=[[...],[...],[...],[...]] (4x4 camera-to-world)")
    return frame.T_wc.to(torch.float32)


def online_bounds(m: DictConfig, first: FieldView, T_first: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """mapper.bounds when given, else the first frame's box grown by mapper.online_margin (a live system sees only
    what is in front of it; the box must hold every later depth reading to map it)."""
    if m.get("bounds") is not None:
        lo, hi = (torch.tensor(list(b), dtype=torch.float32) for b in m.bounds)
        check_bounds(lo, hi, T_first[None, :3, 3])
        return lo, hi
    return bounds_from_views([first.depth], [first.K], [T_first], float(m.online_margin))


def settings_from(m: DictConfig) -> tuple[Sampling, LossWeights, TrackingSettings, MappingSettings]:
    plain = lambda node: OmegaConf.to_container(node, resolve=True)  # noqa: E731
    return (Sampling(**plain(m.sampling)), LossWeights(**plain(m.weights), **plain(m.loss)),
            TrackingSettings(**plain(m.tracking)), MappingSettings(**plain(m.mapping)))


def scene_frames(cfg: DictConfig):
    """(scene name, its frames) from data and task.scene / task.frames (the first N frames)."""
    dataset = dataset_for(cfg.data, cfg.task.get("scene"), "task.scene")
    check_data_classes(dataset, configured_class_set(cfg), str(cfg.data.name), "the Sem-SLAM field's renderings")
    scenes = list(dataset.scenes)
    if not scenes:
        raise ConfigError(f"data={cfg.data.name} holds no scenes")
    scene = cfg.task.get("scene") or scenes[0]
    if scene not in scenes:
        raise ConfigError(f"task.scene={scene} is not a scene of data={cfg.data.name} ({', '.join(scenes[:5])} ...)")
    frames = dataset.select_scenes([scene])
    limit = cfg.task.get("frames")
    indices = list(range(len(frames) if not limit else min(int(limit), len(frames))))
    return scene, frames, indices


class MotionFromOrb:
    """mapper.tracking.guess=orb: our ORB RGB-D front end runs beside the field tracker on the full-size frames, and
    each frame's guess is the last tracked pose moved by ORB's motion since the last frame (T_last^-1 T_this in
    ORB's own map, anchored nowhere: no ground truth is read). None where ORB has no pose for either frame or
    started a new map between them; the loop then falls back to the constant-velocity guess."""

    def __init__(self, orb: DictConfig):
        """`orb`: an OrbTracker node (poses=semslam's poses.orb.source, poses=orb's settings)."""
        self.stream = instantiate(orb, anchor="identity").open()
        self.last: torch.Tensor | None = None
        self.last_segment = -1

    def step(self, frame: RGBDFrame) -> torch.Tensor | None:
        T = self.stream.step(frame)
        segment = self.stream.frame_segment[-1] if self.stream.frame_segment else -1
        motion = None
        if T is not None and self.last is not None and segment == self.last_segment:
            motion = (invert(self.last) @ T.double()).to(torch.float32)
        self.last, self.last_segment = (T.double() if T is not None else None), segment
        return motion


@dataclass
class OnlineOutcome:
    """What one run leaves: the field, every frame's record, the held-out views at their tracked poses, the
    ground truth and estimated trajectories, timings."""

    field: SemanticField
    slam: OnlineSLAM
    heldout: list[FieldView]
    estimate: Trajectory
    reference: Trajectory
    seconds: float
    wall_seconds: float
    bounds: tuple
    records: list[FrameRecord] = dc_field(default_factory=list)
    classes: ClassSet = SCANNET20


def new_field(m: DictConfig, seed: int, lo, hi, num_classes: int, feature_dim: int,
              fusion: str | None = None) -> SemanticField:
    """mapper.field over the box [lo, hi], its initial weights drawn from `seed` alone (the global generator is left
    as it was), so each row of task=semslam_ablation starts as task=semslam would, whatever ran before it."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        field = instantiate(m.field, **({"fusion": fusion} if fusion else {}))(
            lo=lo, hi=hi, num_classes=num_classes, feature_dim=feature_dim)
    return compiled_as_configured(m, field)


def compiled_as_configured(m: DictConfig, field: SemanticField) -> SemanticField:
    """mapper.compile=true: the field's networks through torch.compile (SemanticField.compile_networks)."""
    if not m.get("compile"):
        return field
    try:
        return field.compile_networks()
    except RuntimeError as error:
        raise ConfigError(f"mapper.compile=true: {error}") from None


def run_online(cfg: DictConfig, frames, indices: list[int], label_source, *, weights: LossWeights | None = None,
               fusion: str | None = None, on_mapped: Callable[[OnlineSLAM], None] | None = None,
               on_failure: Callable[[OnlineSLAM, list[float]], None] | None = None, progress: bool = True,
               desc: str = "Sem-SLAM") -> OnlineOutcome:
    """Step the frames (indices into `frames`) through a new OnlineSLAM; the pose source is cfg.poses."""
    m = cfg.mapper
    sampling, default_weights, tracking, mapping = settings_from(m)
    weights = weights or default_weights
    size = tuple(m.image_size)
    heldout_every = int(m.heldout_every)
    if len(indices) < mapping.window:
        raise ConfigError(f"the sequence has {len(indices)} frames, fewer than the keyframe window "
                          f"(mapper.mapping.window={mapping.window}): give more frames or a smaller window")
    fixed = None
    if cfg.poses.name in FIXED_POSES:
        track = instantiate(cfg.poses.source).run([frames[i] for i in indices], progress=False)
        fixed = track.T_wc
        if fixed[0] is None:
            raise ConfigError(f"poses={cfg.poses.name} gives the first frame {frames[indices[0]].frame_id} no pose")
    elif cfg.poses.name != "semslam":
        raise ConfigError(f"task=semslam takes poses=semslam (track) or poses={'|'.join(FIXED_POSES)} (given), "
                          f"not poses={cfg.poses.name}")
    first_frame = frames[indices[0]]
    T0 = fixed[0].to(torch.float32) if fixed is not None else first_pose(cfg, first_frame)
    classes = configured_class_set(cfg)
    first = frame_view(first_frame, label_source, size, classes.num_classes)
    lo, hi = online_bounds(m, first, T0)
    feature_dim = 0 if first.features is None else int(first.features.shape[0])
    field = new_field(m, int(cfg.seed or 0), lo, hi, classes.num_classes, feature_dim, fusion)
    slam = OnlineSLAM(field, sampling, weights, mapping, None if fixed is not None else tracking,
                      float(m.grid_lr), float(m.network_lr), int(cfg.seed or 0))
    motions = MotionFromOrb(cfg.poses.orb.source) if fixed is None and tracking.guess == "orb" else None
    truth, stamps, heldout = [], [], []
    started, busy = time.perf_counter(), 0.0
    bar = tqdm(indices, desc=desc, unit="frame", disable=not progress)
    try:
        for k, i in enumerate(bar):
            frame = first_frame if k == 0 else frames[i]
            view = first if k == 0 else frame_view(frame, label_source, size, classes.num_classes)
            T_given = T0 if k == 0 else (None if fixed is None else fixed[k])
            if fixed is not None and T_given is None:
                log.warning("frame %s/%s has no pose from poses=%s: skipped", frame.scene, frame.frame_id,
                            cfg.poses.name)
                continue
            held = k % heldout_every == heldout_every // 2 and k > 0
            truth.append(frame.T_wc)
            stamps.append(float(frame.timestamp))
            t0 = time.perf_counter()
            motion = motions.step(frame) if motions is not None else None
            orb_seconds = time.perf_counter() - t0
            record = slam.step(view, T_given, held, motion)
            record.track_seconds += orb_seconds if record.tracked else 0.0
            busy += time.perf_counter() - t0
            if held:
                heldout.append(FieldView(view.rgb, view.depth, view.probs, view.labelled, view.K, record.T_wc,
                                         view.features, view.truth, view.name))
            if record.mapped and on_mapped is not None:
                on_mapped(slam)
            loss = record.map_loss if record.mapped else record.track_loss
            bar.set_postfix(fps=f"{len(slam.records) / max(busy, 1e-9):.2f}",
                            loss="-" if math.isnan(loss) else f"{loss:.3f}",
                            failures=sum(r.failed for r in slam.records))
    except SemmapError:
        if on_failure is not None:
            on_failure(slam, stamps)
        raise
    finally:
        bar.close()
    estimate = trajectory_of(slam, stamps)
    have = [j for j, T in enumerate(truth) if T is not None]
    reference = Trajectory(torch.tensor([stamps[j] for j in have], dtype=torch.float64),
                           torch.stack([truth[j].double() for j in have]) if have else torch.zeros(0, 4, 4))
    return OnlineOutcome(field, slam, heldout, estimate, reference, busy, time.perf_counter() - started,
                         (lo.tolist(), hi.tolist()), slam.records, classes)


def trajectory_of(slam: OnlineSLAM, stamps: list[float]) -> Trajectory:
    """The poses stepped so far as a Trajectory (stamps: one per record)."""
    return Trajectory(torch.tensor(stamps[:len(slam.records)], dtype=torch.float64),
                      torch.stack([r.T_wc.double() for r in slam.records]) if slam.records else torch.zeros(0, 4, 4))


def ate_of(outcome: OnlineOutcome, align: str):
    """(comparison or None, why not): ATE of the estimate against the frames' own poses (evo's definition)."""
    if len(outcome.reference) < 2:
        return None, "the frames have no ground-truth poses"
    try:
        return compare_trajectories(outcome.estimate, outcome.reference, align, 1e-6, 1), ""
    except TrajectoryEvaluationError as error:
        return None, str(error)


def scores_of(outcome: OnlineOutcome, m: DictConfig, progress: bool) -> ViewScores:
    """The field rendered at the held-out frames' tracked poses."""
    outcome.field.eval()
    sampling = settings_from(m)[0]
    return score_views(outcome.field, outcome.heldout, sampling, 1.0, float(m.min_opacity),
                       lambda items: tqdm(items, desc="rendering held-out views", unit="view", disable=not progress))


def figures_of(outcome: OnlineOutcome, scores: ViewScores) -> dict:
    """The report's figures in one row: mIoU and its input, depth L1, PSNR, ATE (filled by the caller)."""
    metrics = scores.metrics(list(outcome.classes.names))
    records = outcome.records
    tracked = [r for r in records if r.tracked]
    frames = len(records)
    return {"miou": metrics["miou"], "per_class_iou": metrics["per_class_iou"], "input_miou": metrics["input_miou"],
            "overall_acc": metrics["overall_acc"], "input_overall_acc": metrics["input_overall_acc"],
            "depth_l1": metrics["depth_l1"], "psnr": metrics["psnr"], "coverage": metrics["coverage"],
            "tracking_failures": sum(r.failed for r in records),
            "failed_frames": [r.name for r in records if r.failed],
            "failure_reasons": {r.name: r.reason for r in records if r.failed},
            "fps": frames / outcome.seconds if outcome.seconds > 0 else math.nan,
            "fps_with_loading": frames / outcome.wall_seconds if outcome.wall_seconds > 0 else math.nan,
            "tracking_ms": 1000 * sum(r.track_seconds for r in tracked) / len(tracked) if tracked else 0.0,
            "mapping_ms_per_frame": 1000 * sum(r.map_seconds for r in records[1:]) / max(frames - 1, 1),
            "first_mapping_s": records[0].map_seconds if records else math.nan,
            "mappings": sum(r.mapped for r in records), "keyframes": sum(r.keyframe for r in records),
            "heldout_views": len(outcome.heldout), "tracked": bool(tracked),
            "params": sum(p.numel() for p in outcome.field.parameters()), "frames": frames}


def frame_errors(outcome: OnlineOutcome, comparison) -> list[float]:
    """Each record's translation error (m) after alignment, from the comparison's matched poses (nan: unmatched)."""
    errors = [math.nan] * len(outcome.records)
    if comparison is not None:
        stamps = outcome.estimate.timestamps.tolist()
        where = {stamp: k for k, stamp in enumerate(stamps)}
        for stamp, error in zip(comparison.timestamps.tolist(), comparison.ate.tolist()):
            if stamp in where:
                errors[where[stamp]] = float(error)
    return errors


def timeline_of(outcome: OnlineOutcome, errors: list[float]) -> FrameTimeline:
    records = outcome.records
    column = lambda f, dtype=float: np.array([f(r) for r in records], dtype=dtype)  # noqa: E731
    return FrameTimeline(column(lambda r: r.track_loss if r.tracked else math.nan), column(lambda r: r.failed, bool),
                         column(lambda r: r.mapped, bool), column(lambda r: r.keyframe, bool),
                         column(lambda r: r.heldout, bool), column(lambda r: r.track_seconds),
                         column(lambda r: r.map_seconds), np.array(errors, dtype=float))


FRAME_COLUMNS = ("index", "frame", "tracked", "failed", "heldout", "keyframe", "mapped", "track_ms", "map_ms",
                 "track_loss", "map_loss", "error_m", "x", "y", "z", "reason")


def frames_csv(outcome: OnlineOutcome, errors: list[float]) -> str:
    """One row per frame of what the loop did with it (FRAME_COLUMNS), for a spreadsheet or pandas."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(FRAME_COLUMNS)
    short = lambda v: "" if math.isnan(v) else f"{v:.6g}"  # noqa: E731
    for r, error in zip(outcome.records, errors):
        x, y, z = (float(v) for v in r.T_wc[:3, 3])
        writer.writerow([r.index, r.name, int(r.tracked), int(r.failed), int(r.heldout), int(r.keyframe),
                         int(r.mapped), f"{1000 * r.track_seconds:.1f}", f"{1000 * r.map_seconds:.1f}",
                         short(r.track_loss), short(r.map_loss), short(error), f"{x:.6f}", f"{y:.6f}", f"{z:.6f}",
                         r.reason])
    return out.getvalue()
