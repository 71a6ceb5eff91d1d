"""Frames to observations: the prediction grid, the label source's output (checked), depth validity, the map
points seen in the frame; with counts of what was seen (pixels left out, label time, label accuracy)."""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor

from semmap.errors import SemmapError
from semmap.mapping.frames import check_crop_rescale, depth_validity, grid_to_frame_pixels, prediction_grid
from semmap.observation import KeypointObservations, Observation
from semmap.types import LabelPrediction, RGBDFrame
from semmap.utils.metrics import confusion_matrix
from semmap.utils.probabilities import ProbabilityError, check_probabilities, predicted_labels


@dataclass(frozen=True)
class GridSettings:
    """The prediction grid (central fraction `crop` of each side, resized by `rescale`) and the usable depth."""

    crop: float = 1.0
    rescale: float = 1.0
    min_depth: float = 0.1
    max_depth: float = 10.0

    def __post_init__(self):
        check_crop_rescale(self.crop, self.rescale)


class TrackKeypoints:
    """The keypoint observations of a track's map points (tracking.map.MapPoints), frame by frame."""

    def __init__(self, map_points):
        self.positions_w = torch.as_tensor(map_points.positions_w, dtype=torch.float32)
        colours = map_points.colors
        self.colours = None if colours is None else torch.as_tensor(colours, dtype=torch.float32) / 255.0
        self.frame = torch.as_tensor(map_points.obs_frame, dtype=torch.int64)
        self.point = torch.as_tensor(map_points.obs_point, dtype=torch.int64)
        self.uv = torch.as_tensor(map_points.obs_uv, dtype=torch.float32)

    def in_frame(self, index: int, frame_hw: tuple[int, int], grid: GridSettings) -> KeypointObservations:
        """The observations made in frame `index`, their pixels moved onto the prediction grid."""
        mine = (self.frame == index).nonzero().squeeze(1)
        uv = grid_to_frame_pixels(self.uv[mine], frame_hw, grid.crop, grid.rescale)
        return KeypointObservations(self.point[mine], uv, self.positions_w, self.colours)


def check_prediction(pred: LabelPrediction, grid: RGBDFrame, num_classes: int, where: str) -> None:
    """Refuse predictions of the wrong size or that are not probability distributions."""
    probs, labelled = pred.probs, pred.labelled
    if probs.dim() != 3 or probs.shape[0] != num_classes or tuple(probs.shape[1:]) != (grid.height, grid.width):
        raise SemmapError(f"{where}: the label source gave probabilities of shape {tuple(probs.shape)}, expected "
                          f"({num_classes}, {grid.height}, {grid.width}) (the frame's prediction grid)")
    if tuple(labelled.shape) != (grid.height, grid.width):
        raise SemmapError(f"{where}: labelled mask {tuple(labelled.shape)} does not match the prediction grid")
    try:
        check_probabilities(probs[:, labelled], dim=0)
    except ProbabilityError as error:
        raise SemmapError(f"{where}: {error}") from None


class Observer:
    """Makes the observations of one scene, one frame at a time, and counts what it saw.

    label_source(frame on the grid) -> LabelPrediction. Counts: frames, label_seconds, pixels (no_depth,
    out_of_range, used), confusion (C,C) of the label source against ground truth on labelled pixels.
    """

    def __init__(self, label_source: Callable, grid: GridSettings, num_classes: int,
                 timer: Callable[[], float] = time.perf_counter):
        self.label_source, self.grid, self.num_classes, self.timer = label_source, grid, int(num_classes), timer
        self.frames = 0
        self.label_seconds = 0.0
        self.pixels: Counter = Counter()
        self.confusion = torch.zeros(self.num_classes, self.num_classes, dtype=torch.int64)

    def observe(self, frame: RGBDFrame, T_wc: Tensor, index: int = -1,
                keypoints: KeypointObservations | None = None) -> Observation:
        g = self.grid
        grid = prediction_grid(frame.with_(T_wc=T_wc), g.crop, g.rescale)
        start = self.timer()
        pred = self.label_source(grid)
        self.label_seconds += self.timer() - start
        pred = LabelPrediction(pred.probs.to(torch.float32), pred.labelled.to(torch.bool), pred.features)
        check_prediction(pred, grid, self.num_classes, f"{frame.scene}/{frame.frame_id}")
        confusion = None
        if grid.label is not None:
            keep = pred.labelled
            confusion = confusion_matrix(predicted_labels(pred.probs, dim=0)[keep], grid.label[keep],
                                         self.num_classes)
            self.confusion += confusion
        valid, counts = depth_validity(grid.depth[0], g.min_depth, g.max_depth)
        self.pixels.update(counts)
        self.pixels["used"] += int(valid.sum())
        self.frames += 1
        return Observation(grid, pred.probs, pred.labelled, valid, index, keypoints, pred.features, confusion,
                           timer=self.timer)
