"""Online Sem-SLAM: each new frame is tracked against the field (or takes a given pose), and every few frames the
field is mapped on pixels from a window of keyframes (the paper's section 3.4, SNI-SLAM's schedule)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field as dc_field, replace

import torch
from kornia.geometry.liegroup import Se3
from torch import Tensor

from semmap.errors import SemmapError
from semmap.neural.batch import FieldView, in_world, sample_patches
from semmap.neural.field import SemanticField
from semmap.neural.losses import LossWeights
from semmap.neural.optimise import Sampling, make_optimizer, step_losses
from semmap.neural.photometric import ReferenceFrame
from semmap.neural.tracking import TrackingSettings, TrackResult, constant_velocity, pose_change, track_view

SELECTIONS = ("recent", "random")


class FieldDiverged(SemmapError):
    """A mapping or tracking loss became NaN or infinite at a named frame."""


@dataclass(frozen=True)
class MappingSettings:
    """first_iterations on the first frame, then `iterations` every `every` frames on `patches` patches of
    `patch_size` pixels (`stratified` + `surface` samples per ray) drawn from the current frame and up to window - 1 keyframes (`selection`: the most recent
    ones, or a random draw from all); a frame becomes a keyframe every `keyframe_every` frames. joint_poses: the
    tracked poses of the mapped views (all but the first frame's) are optimised with the field (SNI-SLAM's
    joint_opt, a bundle adjustment over the window), by Adam at `pose_lr` on an se(3) update of each."""

    first_iterations: int = 100
    iterations: int = 10
    every: int = 5
    window: int = 5
    keyframe_every: int = 5
    selection: str = "recent"
    patches: int = 8
    patch_size: int = 8
    stratified: int = 16
    surface: int = 8
    joint_poses: bool = False
    pose_lr: float = 0.001


@dataclass
class FrameRecord:
    """What the loop did with one frame: its pose (4,4), whether it was tracked and failed (and why), held out,
    a keyframe, mapped after; seconds spent tracking and mapping; the last losses."""

    index: int
    name: str
    T_wc: Tensor
    tracked: bool = False
    failed: bool = False
    reason: str = ""
    heldout: bool = False
    keyframe: bool = False
    mapped: bool = False
    track_seconds: float = 0.0
    map_seconds: float = 0.0
    track_loss: float = math.nan
    map_loss: float = math.nan


def select_window(keyframes: list, size: int, selection: str, generator: torch.Generator) -> list:
    """Up to `size` of the keyframes (in their order): the last ones ('recent') or a random draw ('random')."""
    if selection not in SELECTIONS:
        raise ValueError(f"keyframe selection must be one of {', '.join(SELECTIONS)}, got {selection!r}")
    if size <= 0 or not keyframes:
        return []
    if selection == "recent" or len(keyframes) <= size:
        return keyframes[-size:]
    pick = torch.randperm(len(keyframes), generator=generator)[:size].sort().values
    return [keyframes[i] for i in pick.tolist()]


@dataclass
class OnlineSLAM:
    """The state of one online run over a sequence; `step(view, T_given, heldout)` processes the next frame.

    tracking None: every frame needs a given pose (poses=gt|file: mapping only). The first frame always needs one.
    With tracking.max_loss_growth set, a tracked frame also fails when its loss exceeds that times the median of the
    last ten tracked frames' (the tracker has lost the map: the loss still drops from its guess, but to a worse fit
    than before).
    """

    field: SemanticField
    sampling: Sampling
    weights: LossWeights
    mapping: MappingSettings
    tracking: TrackingSettings | None = None
    grid_lr: float = 0.01
    network_lr: float = 0.001
    seed: int = 0
    records: list[FrameRecord] = dc_field(default_factory=list)
    keyframes: list[FieldView] = dc_field(default_factory=list)
    keyframe_indices: list[int] = dc_field(default_factory=list)

    def __post_init__(self):
        self.optimizer = make_optimizer(self.field, self.grid_lr, self.network_lr)
        self.generator = torch.Generator().manual_seed(self.seed)
        self._since_map = 0
        self._map_sampling = replace(self.sampling, stratified=self.mapping.stratified, surface=self.mapping.surface)
        self._reference: ReferenceFrame | None = None  # the last frame that did not fail, at its pose

    def guess(self) -> Tensor:
        """The constant-velocity guess of the next pose: the mean motion per frame over the last
        tracking.velocity_window + 1 frames that did not fail, applied to the last frame (failed frames keep
        their guess, so errors do not compound)."""
        good = [r for r in self.records if not r.failed]
        last = self.records[-1].T_wc
        if len(good) < 2:
            return last.clone()
        window = self.tracking.velocity_window if self.tracking is not None else 1
        first = good[-min(max(window, 1) + 1, len(good))]
        return constant_velocity(first.T_wc, good[-1].T_wc, good[-1].index - first.index, last)

    def step(self, view: FieldView, T_given: Tensor | None = None, heldout: bool = False,
             motion: Tensor | None = None) -> FrameRecord:
        """Track (or take T_given), then map when it is time; view.T_wc is not read. motion (4,4): the camera's
        motion since the last frame from another tracker (T_last^-1 T_this), which makes the guess the last pose
        moved by it instead of the constant-velocity guess."""
        index = len(self.records)
        record = FrameRecord(index, view.name, torch.eye(4), heldout=heldout)
        if T_given is not None:
            record.T_wc = T_given.to(torch.float32)
        elif index == 0:
            raise SemmapError(f"frame {view.name}: the first frame needs a pose to start from")
        elif self.tracking is None:
            raise SemmapError(f"frame {view.name} has no pose and tracking is off")
        else:
            started = time.perf_counter()
            guess = self.guess() if motion is None else self.records[-1].T_wc @ motion.to(torch.float32)
            try:
                reference = self._reference if self.tracking.frame_rgb > 0 else None
                result: TrackResult = track_view(self.field, view, guess, self.tracking, self.weights,
                                                 self.sampling, self.generator, reference)
            except FloatingPointError as error:
                raise FieldDiverged(f"frame {view.name} (index {index}): {error}") from None
            record.track_seconds = time.perf_counter() - started
            record.T_wc, record.tracked, record.failed, record.reason = result.T_wc, True, result.failed, result.reason
            record.track_loss = result.loss_tracked
            # the growth rule's median is over the last ten tracked frames, failed ones included: a view turning
            # onto unmapped space raises the loss of well-tracked frames too, and a median of good frames alone would
            # fail every frame after it (unmapped, so the new space is never mapped)
            growth = self.tracking.max_loss_growth
            recent = ([] if growth is None or record.failed else
                      [r.track_loss for r in self.records if r.tracked and math.isfinite(r.track_loss)][-10:])
            if len(recent) >= 3:
                typical = float(torch.tensor(recent).median())
                if result.loss_tracked > growth * typical and not self.agrees_with_motion(result.T_wc, guess, motion):
                    record.T_wc, record.failed = guess, True
                    record.reason = (f"the tracked loss {result.loss_tracked:.4f} is over {growth:g}x "
                                     f"the recent median {typical:.4f}: the map is lost")
        self.records.append(record)
        posed_view = replace(view, T_wc=record.T_wc)
        usable = not heldout and not record.failed
        if usable and (index == 0 or index % self.mapping.keyframe_every == 0):
            record.keyframe = True
        self._since_map += 1
        if usable and (index == 0 or self._since_map >= self.mapping.every):
            started = time.perf_counter()
            iterations = self.mapping.first_iterations if index == 0 else self.mapping.iterations
            picked = select_window(list(range(len(self.keyframes))), self.mapping.window - 1,
                                   self.mapping.selection, self.generator)
            frames = [self.keyframe_indices[k] for k in picked] + [index]
            record.map_loss = self.map([self.keyframes[k] for k in picked] + [posed_view], iterations, view.name,
                                       index, frames)
            posed_view = replace(posed_view, T_wc=record.T_wc)
            record.map_seconds = time.perf_counter() - started
            record.mapped = True
            self._since_map = 0
        if record.keyframe:
            self.keyframes.append(posed_view)
            self.keyframe_indices.append(index)
        if not record.failed:
            self._reference = ReferenceFrame(view.rgb, view.depth, view.K, record.T_wc)
        return record

    def agrees_with_motion(self, T_tracked: Tensor, guess: Tensor, motion: Tensor | None) -> bool:
        """With a motion from another tracker (guess=orb), whether the tracked pose stays within
        tracking.agree_translation metres and agree_rotation_deg degrees of the guess it gave: two trackers agree,
        so a loss over the growth limit means the view turned onto thinly mapped space, not that the map is lost."""
        if motion is None or self.tracking.agree_translation <= 0:
            return False
        metres, degrees = pose_change(T_tracked, guess)
        return metres <= self.tracking.agree_translation and degrees <= self.tracking.agree_rotation_deg

    def map(self, views: list[FieldView], iterations: int, name: str, index: int, frames: list[int]) -> float:
        """`iterations` steps on the views' patches -> the last total loss; FieldDiverged on a non-finite one.
        frames: each view's frame index; with mapping.joint_poses the tracked views' poses move with the field, and
        the moved poses are written back to their records and keyframes."""
        adjust = self.mapping.joint_poses and self.tracking is not None and any(f > 0 for f in frames)
        if adjust:
            moving = torch.tensor([f > 0 for f in frames])  # the first frame's pose fixes the map's frame
            start = torch.stack([v.T_wc.to(torch.float32) for v in views])
            xi = torch.zeros(len(views), 6, requires_grad=True)
            pose_optimizer = torch.optim.Adam([xi], lr=self.mapping.pose_lr)
            in_camera = [replace(v, T_wc=torch.eye(4)) for v in views]
        total = math.nan
        for _ in range(iterations):
            if adjust:
                poses = start @ Se3.exp(xi * moving[:, None]).matrix()
                batch = sample_patches(in_camera, self.mapping.patches, self.mapping.patch_size, self.generator)
                batch = in_world(batch, poses)
            else:
                batch = sample_patches(views, self.mapping.patches, self.mapping.patch_size, self.generator)
            terms = step_losses(self.field, batch, self._map_sampling, self.weights, self.generator)
            bad = [k for k, v in terms.items() if not bool(torch.isfinite(v))]
            if bad:
                raise FieldDiverged(f"frame {name} (index {index}): the mapping loss became non-finite "
                                    f"({', '.join(bad)}): lower the learning rates (mapper.grid_lr, mapper.network_lr)")
            self.optimizer.zero_grad(set_to_none=True)
            if adjust:
                pose_optimizer.zero_grad(set_to_none=True)
            terms["total"].backward()
            self.optimizer.step()
            if adjust:
                pose_optimizer.step()
            total = float(terms["total"].detach())
        if adjust:
            with torch.no_grad():
                poses = start @ Se3.exp(xi * moving[:, None]).matrix()
            self.move_poses(frames, poses)
        return total

    def move_poses(self, frames: list[int], poses: Tensor):
        """Write the jointly optimised poses (V,4,4) of frames (V frame indices) to their records and keyframes."""
        where = {f: k for k, f in enumerate(self.keyframe_indices)}
        for f, T in zip(frames, poses):
            if f == 0:
                continue
            self.records[f].T_wc = T.detach().clone()
            if f in where:
                self.keyframes[where[f]] = replace(self.keyframes[where[f]], T_wc=self.records[f].T_wc)

