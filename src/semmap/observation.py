"""One labelled observation, the input of every map, with the work that several maps share computed once.

An `Observation` is a frame on its prediction grid (crop c, rescale r) with the pose used for mapping, the label
source's class probabilities and masks, the map points seen in it (where the pose source keeps them) and the
network's features (where the label source gives them). The unprojection of its valid pixels and the ray
casting at each resolution are cached on it, so the single-view map and the voxel maps of one resolution share
them; the time spent on each cached step is recorded, so that every map that uses a step is charged for it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

from torch import Tensor

from semmap.geometry.projection import unproject_pixels
from semmap.geometry.scan import ScanKeys, scan_keys
from semmap.types import RGBDFrame


@dataclass
class KeypointObservations:
    """Map points seen in one frame: point (K,) int64 ids and uv (K,2) float32 their keypoints' pixels on the
    prediction grid; positions_w (P,3) float32 and colours (P,3) in [0,1] or None, of all the track's points."""

    point: Tensor
    uv: Tensor
    positions_w: Tensor
    colours: Tensor | None = None


@dataclass
class Unprojected:
    """The usable pixels (valid depth) as world points, in row-major pixel order.

    points_w (N,3) float32; pixel (N,) int64 flat indices into (H,W); probs (N,C) float32; rgb (N,3) in [0,1];
    labelled (N,) bool.
    """

    points_w: Tensor
    pixel: Tensor
    probs: Tensor
    rgb: Tensor
    labelled: Tensor


@dataclass
class Observation:
    """A labelled frame on its prediction grid (see the module docstring).

    frame: RGBDFrame on the grid, frame.T_wc the pose used for mapping; probs (C,H,W) float32; labelled (H,W)
    bool (pixels with a prediction); valid (H,W) bool (depth usable); index: the frame's index in its scene;
    keypoints: KeypointObservations or None; features (F,H,W) or None; confusion (C,C) int64 or None: the label
    source against the ground truth on this frame's labelled pixels (rows truth).
    """

    frame: RGBDFrame
    probs: Tensor
    labelled: Tensor
    valid: Tensor
    index: int = -1
    keypoints: KeypointObservations | None = None
    features: Tensor | None = None
    confusion: Tensor | None = None
    timer: Callable[[], float] = time.perf_counter
    _cache: dict = field(default_factory=dict, repr=False)
    _cost: dict = field(default_factory=dict, repr=False)
    _touched: set = field(default_factory=set, repr=False)
    _fresh: float = field(default=0.0, repr=False)

    @property
    def T_wc(self) -> Tensor:
        """(4,4) camera-to-world pose used for mapping."""
        return self.frame.T_wc

    @property
    def num_classes(self) -> int:
        return int(self.probs.shape[0])

    def shared(self, key, compute: Callable):
        """The result of a step several maps share, computed once by the first that asks; every map that asks
        is charged its cost (key: any hashable naming the step and its settings)."""
        self._touched.add(key)
        if key not in self._cache:
            start = self.timer()
            self._cache[key] = compute()
            self._cost[key] = self.timer() - start
            self._fresh += self._cost[key]
        return self._cache[key]

    def unprojected(self) -> Unprojected:
        """The valid pixels as world points with their predictions and colours (computed once)."""

        def compute() -> Unprojected:
            grid = self.frame
            points, pixel = unproject_pixels(grid.depth[0], grid.K, self.T_wc, self.valid)
            probs = self.probs.reshape(self.num_classes, -1).index_select(1, pixel).T.contiguous()
            rgb = grid.rgb.reshape(3, -1).index_select(1, pixel).T
            labelled = self.labelled.reshape(-1).index_select(0, pixel)
            return Unprojected(points, pixel, probs, rgb, labelled)

        return self.shared("unprojected", compute)

    def scan(self, resolution: float, max_range: float = -1.0, coherence=None) -> ScanKeys:
        """The free and occupied voxels of this frame's rays at one resolution (computed once per setting).

        coherence: None casts every ray whole (OctoMap's rule), or a CoherentRays that skips the stretches
        neighbouring rays cross (equal settings share one cast). Raises OutsideTreeError when the camera lies outside the 16-bit octree.
        """
        cloud = self.unprojected()

        def compute() -> ScanKeys:
            ray_start = None
            if coherence is not None:
                grid = self.frame
                starts = coherence.starts(grid.depth[0], self.valid, resolution, float(grid.K[0, 0]))
                ray_start = starts.reshape(-1).index_select(0, cloud.pixel)
            return scan_keys(self.T_wc[:3, 3].float(), cloud.points_w, resolution, max_range, ray_start)

        return self.shared(("scan", float(resolution), float(max_range), repr(coherence)), compute)

    # -- accounting of shared work (used by the pipeline's timer) --------------------------------------------
    def begin_account(self) -> None:
        """Start recording which shared steps the next caller uses."""
        self._touched, self._fresh = set(), 0.0

    def end_account(self) -> tuple[float, float]:
        """(seconds of shared steps computed since begin_account, seconds of all shared steps used since)."""
        return self._fresh, sum(self._cost[k] for k in self._touched)
