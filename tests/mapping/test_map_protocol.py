"""The map protocol and the pure pipeline: a map written here joins task=maps by config alone and is scored
through render; shared work is computed once and charged to every map that uses it."""

from __future__ import annotations

import math

import pytest
import torch

from semmap.mapping.protocol import SemanticMap
from semmap.mapping.single_view import SingleViewMap
from semmap.mapping.voxel_map import VoxelMap
from semmap.mapping.fusion import BayesFusion, MaxFusion
from semmap.mapping.multi_view import MultiViewMap
from semmap.observation import Observation
from semmap.pipeline import BuildStats, View, build_maps, score_maps
from semmap.types import RGBDFrame

from helpers import MajorityMap

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def frame(label: torch.Tensor, depth: float = 2.0) -> RGBDFrame:
    H, W = label.shape
    K = torch.tensor([[100.0, 0, W / 2], [0, 100.0, H / 2], [0, 0, 1]], dtype=torch.float64)
    return RGBDFrame(torch.rand(3, H, W), torch.full((1, H, W), depth), K, torch.eye(4, dtype=torch.float64), label,
                     frame_id="0", scene="s")


def observation(label: torch.Tensor, timer=None) -> Observation:
    f = frame(label)
    probs = torch.nn.functional.one_hot(label, 21).permute(2, 0, 1).float()
    kwargs = {"timer": timer} if timer else {}
    return Observation(f, probs, label > 0, torch.ones_like(label, dtype=torch.bool), 0, **kwargs)


def test_every_shipped_map_follows_the_protocol():
    maps = [SingleViewMap(), MultiViewMap(), VoxelMap(0.05, BayesFusion()), VoxelMap(0.05, MaxFusion()), MajorityMap()]
    assert all(isinstance(m, SemanticMap) for m in maps)


def test_a_map_without_elements_is_scored_through_render():
    label = torch.full((20, 30), 3)
    label[:, :10] = 5  # a third of the pixels are class 5
    m = MajorityMap()
    build_maps([observation(label)], {"majority": m})
    scores = score_maps({"majority": m}, [View(frame(label).K, torch.eye(4), label)], [], None)["majority"]
    metrics = scores.inference.metrics()
    assert metrics["coverage"] == 1.0
    assert metrics["overall_acc"] == pytest.approx(2 / 3)
    assert math.isnan(scores.matched_3d["acc_3d"])


def test_voxel_maps_of_one_resolution_share_one_ray_cast():
    label = torch.randint(1, 21, (24, 32))
    obs = observation(label)
    bayes, mx, coarse = VoxelMap(0.05, BayesFusion()), VoxelMap(0.05, MaxFusion()), VoxelMap(0.1, BayesFusion())
    build_maps([obs], {"bayes": bayes, "max": mx, "coarse": coarse})
    scans = [k for k in obs._cache if k != "unprojected"]
    assert len(scans) == 2  # one per resolution, not per map
    assert torch.equal(bayes.logodds, mx.logodds) and torch.equal(bayes.codes, mx.codes)
    alone = VoxelMap(0.05, BayesFusion())
    alone.integrate(observation(label))
    assert torch.equal(alone.logodds, bayes.logodds)


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class Worker:
    """A map that spends `own` seconds and uses the shared step `step` (costing 10 s) if given."""

    def __init__(self, clock: FakeClock, own: float, step: str | None):
        self.clock, self.own, self.step = clock, own, step

    def integrate(self, obs: Observation) -> None:
        self.clock.now += self.own
        if self.step:
            obs.shared(self.step, lambda: setattr(self.clock, "now", self.clock.now + 10.0))


def test_shared_steps_are_charged_to_every_map_that_uses_them():
    clock = FakeClock()
    maps = {"first": Worker(clock, 1.0, "rays"), "second": Worker(clock, 2.0, "rays"), "alone": Worker(clock, 3.0, None)}
    stats = build_maps([observation(torch.ones(4, 4, dtype=torch.int64), timer=clock)], maps, timer=clock,
                       stats=BuildStats())
    assert stats.seconds == {"first": 11.0, "second": 12.0, "alone": 3.0}
    assert clock.now == 16.0  # the shared step ran once
    assert stats.ms_per_frame("second") == 12000.0
