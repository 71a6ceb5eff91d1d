"""Map building blocks with known answers: occupancy, label fusion, product of experts, multi-view statistics,
rendering, unprojection, prediction grid, teleport detection, atomic exports."""

from __future__ import annotations

import math

import numpy as np
import pyoctomap
import pytest
import torch
from scipy.stats import entropy

from semmap.errors import ConfigError, DataError
from semmap.evaluation.maps import Score2D, voxel_majority
from semmap.mapping.multi_view_stats import multiview_statistics, observation_pairs, point_truth
from semmap.geometry.projection import project_points, transform_points, unproject_pixels
from semmap.geometry.se3 import look_at
from semmap.mapping.export import load_npz, read_ply, save_npz, write_ply
from semmap.mapping.frames import depth_validity, grid_to_frame_pixels, prediction_grid
from semmap.mapping.fusion import BayesFusion, MaxFusion
from semmap.mapping.multi_view import MultiViewMap
from semmap.mapping.occupancy import OccupancyModel, logodds
from semmap.mapping.probabilities import majority_vote, product_of_experts, segment_mean
from semmap.mapping.protocol import MapElements, render_elements
from semmap.mapping.render import render_index
from semmap.mapping.voxel_map import VoxelMap
from semmap.pipeline import drop_teleports
from semmap.tasks.map_config import map_configs
from semmap.types import Intrinsics, RGBDFrame
from semmap.utils.probabilities import ProbabilityError, check_probabilities, kl_divergence


# -- occupancy -----------------------------------------------------------------------------------------------------
def test_occupancy_model_defaults_are_octomaps_own():
    tree = pyoctomap.OcTree(0.1)  # OctoMap's defaults, nothing set
    m = OccupancyModel()
    assert m.occupancy_threshold == pytest.approx(tree.getOccupancyThres(), abs=1e-7)
    assert m.hit == pytest.approx(tree.getProbHitLog(), abs=1e-7)
    assert m.miss == pytest.approx(tree.getProbMissLog(), abs=1e-7)
    assert m.lo == pytest.approx(tree.getClampingThresMinLog(), abs=1e-7)
    assert m.hi == pytest.approx(tree.getClampingThresMaxLog(), abs=1e-7)
    values = torch.zeros(1)
    for _ in range(10):
        values = m.update(values, hit=True)
    assert float(values) == pytest.approx(logodds(0.971), abs=1e-6)  # clamped
    for _ in range(3):
        values = m.update(values, hit=False)
    assert float(values) == pytest.approx(logodds(0.971) + 3 * logodds(0.4), abs=1e-5)
    assert bool(m.occupied(values)) and not bool(m.occupied(torch.tensor([-0.01])))
    with pytest.raises(ConfigError):
        OccupancyModel(prob_hit=0.4)


# -- probabilities and fusion ----------------------------------------------------------------------------------------
def test_product_of_experts_on_hand_computed_distributions():
    p = torch.tensor([[0.0, 0.5, 0.3, 0.2], [0.0, 0.2, 0.6, 0.2], [0.0, 0.1, 0.1, 0.8]])
    group = torch.tensor([0, 0, 1])
    poe = product_of_experts(p, group, 2, floor=1e-12)
    # 0.5*0.2 = 0.10, 0.3*0.6 = 0.18, 0.2*0.2 = 0.04 -> / 0.32
    assert torch.allclose(poe[0], torch.tensor([0.0, 0.3125, 0.5625, 0.125]), atol=1e-6)
    assert torch.allclose(poe[1], p[2], atol=1e-6)
    assert torch.allclose(segment_mean(p, group, 2)[0], torch.tensor([0.0, 0.35, 0.45, 0.2]))
    assert torch.allclose(majority_vote(p, group, 2)[0], torch.tensor([0.0, 0.5, 0.5, 0.0]))
    # in log space: 200 confident experts do not underflow, and the product keeps their winner
    many = torch.tensor([[0.0, 0.01, 0.98, 0.01]]).repeat(200, 1)
    poe = product_of_experts(many, torch.zeros(200, dtype=torch.long), 1)
    assert torch.isfinite(poe).all() and float(poe[0, 2]) == pytest.approx(1.0, abs=1e-6)


def test_kl_divergence_matches_scipy():
    gen = torch.Generator().manual_seed(0)
    p = torch.softmax(torch.randn(5, 21, generator=gen), 1)
    q = torch.softmax(torch.randn(5, 21, generator=gen), 1)
    ours = kl_divergence(p, q, floor=1e-12)
    ref = [entropy(p[i].double().numpy(), q[i].double().numpy()) for i in range(5)]
    assert np.allclose(ours.numpy(), ref, atol=1e-5)


def test_check_probabilities_refuses_bad_rows():
    good = torch.tensor([[0.0, 0.4, 0.6]])
    check_probabilities(good)
    for bad, match in ((torch.tensor([[0.0, 0.4, 0.7]]), "sum to one"), (torch.tensor([[0.0, -0.1, 1.1]]), "negative"),
                       (torch.tensor([[0.0, float("nan"), 1.0]]), "NaN")):
        with pytest.raises(ProbabilityError, match=match):
            check_probabilities(bad)


def test_bayes_fusion_is_the_normalised_product_with_a_floor():
    fusion = BayesFusion(num_classes=4, floor=1e-3)
    state = fusion.init(1)
    z1 = torch.tensor([[0.0, 0.6, 0.3, 0.1]])
    z2 = torch.tensor([[0.0, 0.2, 0.7, 0.1]])
    fusion.update(state, torch.tensor([0]), z1)
    fusion.update(state, torch.tensor([0]), z2)
    # uniform prior x z1 x z2 (class 0 floored): [1e-6, 0.12, 0.21, 0.01] / sum
    expected = torch.tensor([1e-3 * 1e-3, 0.12, 0.21, 0.01])
    expected = expected / expected.sum()
    expected = expected.clamp_min(1e-3)
    expected = expected / expected.sum()
    assert torch.allclose(fusion.probabilities(state)[0], expected, atol=1e-5)
    label, conf = fusion.labels(state)
    assert int(label) == 2 and float(conf) == pytest.approx(float(expected[2]), abs=1e-5)
    for _ in range(50):  # a long run of one class never drives another to zero
        fusion.update(state, torch.tensor([0]), torch.tensor([[0.0, 1.0, 0.0, 0.0]]))
    assert float(fusion.probabilities(state)[0].min()) > 1e-4
    assert int(fusion.labels(state)[0]) == 1


def test_max_fusion_rules():
    fusion = MaxFusion(num_classes=4, decay=0.9)
    state = fusion.init(3)
    slots = torch.tensor([0, 1, 2])
    fusion.update(state, slots, torch.tensor([[0, 0.8, 0.1, 0.1], [0, 0.6, 0.3, 0.1], [0, 0.5, 0.4, 0.1]]))
    fusion.update(state, slots, torch.tensor([[0, 0.6, 0.3, 0.1], [0, 0.1, 0.9, 0.0], [0, 0.1, 0.3, 0.6]]))
    label, conf = fusion.labels(state)
    assert label.tolist() == [1, 2, 3]
    # same label: mean 0.7; different, stronger: 0.9 * 0.9; different, stronger: 0.6 * 0.9
    assert torch.allclose(conf, torch.tensor([0.7, 0.81, 0.54]))
    fusion.update(state, torch.tensor([0]), torch.tensor([[0, 0.1, 0.5, 0.4]]))  # weaker disagreement
    assert int(fusion.labels(state)[0][0]) == 1 and float(state["confidence"][0]) == pytest.approx(0.63)


# -- multi-view ------------------------------------------------------------------------------------------------------
def test_multiview_statistics_on_a_hand_made_map():
    # point 0: three observations, two say class 1 (truth 1): product [.084, .042, .001] -> right; point 1: two
    # observations both say 2, truth 3 -> wrong, agreeing; point 2: observations say 2 and 1, truth 1, product
    # [.15, .24, .01] says 2 -> wrong, disagreeing
    probs = torch.tensor([[0, 0.7, 0.2, 0.1], [0, 0.6, 0.3, 0.1], [0, 0.2, 0.7, 0.1],
                          [0, 0.1, 0.8, 0.1], [0, 0.1, 0.6, 0.3],
                          [0, 0.3, 0.6, 0.1], [0, 0.5, 0.4, 0.1]])
    point = torch.tensor([0, 0, 0, 1, 1, 2, 2])
    gt = torch.tensor([1, 1, 1, 3, 3, 1, 1])
    mv = MultiViewMap(floor=1e-9)
    mv.set_points(torch.zeros(4, 3))  # point 3 is never observed
    mv.add(point, probs, gt)
    agg = mv.aggregate()
    assert agg["count"].tolist() == [3, 2, 2, 0] and agg["observed"].tolist() == [True, True, True, False]
    assert len(mv) == 3
    stats = multiview_statistics(point, probs, gt, agg, floor=1e-9)
    assert stats["obs_per_point"] == pytest.approx(7 / 3)
    assert stats["per_feature"]["overall_acc"] == pytest.approx(3 / 7)  # observations 0, 1 and 6
    assert stats["multi_view"]["overall_acc"] == pytest.approx(1 / 3)
    assert stats["wrong_points"] == 2 and stats["wrong_pairs"] == 2
    assert stats["agreement_when_wrong"] == pytest.approx(0.5)
    kl = lambda a, b: float(entropy(a.double().numpy() + 1e-9, b.double().numpy() + 1e-9))  # noqa: E731
    expected = np.mean([(kl(probs[3], probs[4]) + kl(probs[4], probs[3])) / 2,
                        (kl(probs[5], probs[6]) + kl(probs[6], probs[5])) / 2])
    assert stats["kl_when_wrong"] == pytest.approx(expected, rel=1e-3)
    first, second = observation_pairs(point)
    assert sorted(zip(first.tolist(), second.tolist())) == [(0, 1), (0, 2), (1, 2), (3, 4), (5, 6)]
    assert point_truth(point, gt, 4).tolist() == [1, 3, 1, 0]


# -- geometry of map input and rendering -------------------------------------------------------------------------------
def test_unproject_pixels_projects_back_to_its_pixels():
    K = Intrinsics(500.0, 510.0, 31.5, 23.5, 64, 48).K
    gen = torch.Generator().manual_seed(0)
    depth = torch.rand(48, 64, generator=gen) * 3 + 0.5
    depth[0, :5] = 0
    T_wc = look_at(torch.tensor([0.3, -0.2, 1.0]), torch.tensor([0.0, 0.5, 3.0]), torch.tensor([0.0, -1.0, 0.0]))
    valid, counts = depth_validity(depth, 0.6, 3.3)
    assert counts["no_depth"] == 5 and counts["out_of_range"] == int(((depth > 0) & ~valid).sum())
    points, pix = unproject_pixels(depth, K, T_wc, valid)
    uv, z = project_points(transform_points(torch.linalg.inv(T_wc), points.double()), K)
    assert torch.allclose(uv[:, 0], (pix % 64).double(), atol=1e-3)
    assert torch.allclose(uv[:, 1], (pix // 64).double(), atol=1e-3)
    assert torch.allclose(z, depth.reshape(-1)[pix].double(), atol=1e-5)


def test_render_points_and_voxels_with_a_z_buffer():
    K = Intrinsics(100.0, 100.0, 50.0, 40.0, 100, 80).K
    T_wc = torch.eye(4, dtype=torch.float64)
    # two points on the same ray: the nearer one wins; a third elsewhere
    centres = torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0], [0.5, 0.2, 2.0]])
    labels = torch.tensor([3, 5, 7])
    probs = torch.nn.functional.one_hot(labels, 21).float()
    drawn = render_elements(MapElements(centres, labels, torch.ones(3), torch.zeros(3, 3), probs=probs), K, T_wc, 80, 100)
    image = drawn.labels
    assert image[40, 50] == 5 and image[50, 75] == 7 and int((image > 0).sum()) == 2
    assert drawn.probs.shape == (21, 80, 100) and float(drawn.probs[5, 40, 50]) == 1.0
    assert float(drawn.probs[:, 0, 0].sum()) == 0.0 and float(drawn.depth[40, 50]) == pytest.approx(1.0, abs=1e-4)
    # a voxel of side 0.1 m at 2 m covers about 0.1 * 100 / 1.95 = 5 pixels on a side
    index, depth = render_index(torch.tensor([[0.0, 0.0, 2.0]]), K, T_wc, 80, 100, half_size=0.05)
    rows, cols = (index == 0).nonzero(as_tuple=True)
    assert 4 <= int(cols.max() - cols.min() + 1) <= 6 and 4 <= int(rows.max() - rows.min() + 1) <= 6
    assert float(depth[40, 50]) == pytest.approx(2.0, abs=1e-4)
    # behind the camera: nothing
    behind = MapElements(torch.tensor([[0.0, 0.0, -1.0]]), torch.tensor([2]), torch.ones(1), torch.zeros(1, 3))
    assert int((render_elements(behind, K, T_wc, 80, 100).labels > 0).sum()) == 0


def make_frame(h=48, w=64, label=True) -> RGBDFrame:
    gen = torch.Generator().manual_seed(1)
    return RGBDFrame(rgb=torch.rand(3, h, w, generator=gen), depth=torch.rand(1, h, w, generator=gen) * 2 + 0.5,
                     K=Intrinsics(60.0, 60.0, (w - 1) / 2, (h - 1) / 2, w, h).K, T_wc=torch.eye(4, dtype=torch.float64),
                     label=torch.randint(0, 21, (h, w), generator=gen) if label else None, frame_id="7", scene="s")


def test_prediction_grid_keeps_the_geometry():
    frame = make_frame()
    grid = prediction_grid(frame, crop=0.5, rescale=0.5)
    assert (grid.height, grid.width) == (12, 16)
    # a world point projects onto matching pixels of the frame and of the grid
    point = torch.tensor([[0.1, -0.05, 1.5]], dtype=torch.float64)
    uv_frame, _ = project_points(point, frame.K)
    uv_grid, _ = project_points(point, grid.K)
    assert torch.allclose(grid_to_frame_pixels(uv_frame.float(), (48, 64), 0.5, 0.5).double(), uv_grid, atol=1e-4)
    assert prediction_grid(frame) is frame
    with pytest.raises(ConfigError):
        prediction_grid(frame, crop=1.5)


# -- the task's frame choices ---------------------------------------------------------------------------------------
def test_teleports_and_missing_poses():
    poses = [torch.eye(4, dtype=torch.float64) for _ in range(6)]
    for i, T in enumerate(poses):
        T[0, 3] = 0.02 * i
    poses[3] = poses[3].clone()
    poses[3][1, 3] = 5.0  # one pose jumps 5 m away and back
    poses[1] = None
    kept, jumped = drop_teleports(poses, max_jump_m=0.5, max_jump_deg=30)
    assert kept == [0, 2, 4, 5] and jumped == [3]
    smooth = [torch.eye(4, dtype=torch.float64) for _ in range(5)]
    for i, T in enumerate(smooth):
        T[0, 3] = 0.02 * i
    first_bad = [T.clone() for T in smooth]
    first_bad[0][0, 3] = 3.0  # the very first pose is the one that jumps
    assert drop_teleports(first_bad, 0.5, 30) == ([1, 2, 3, 4], [0])
    turned = [T.clone() for T in smooth]
    turned[2][:3, :3] = torch.tensor([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=torch.float64)  # 180 degrees
    assert drop_teleports(turned, 0.5, 30) == ([0, 1, 3, 4], [2])
    assert drop_teleports([None, None], 0.5, 30) == ([], [])



def test_map_keys_come_from_the_config():
    from omegaconf import OmegaConf

    builders = {"single_view": {"_target_": "a.B"}, "bayes": {"_target_": "a.V", "resolution": None},
                "max": {"_target_": "a.V", "resolution": None}}
    cfg = OmegaConf.create({"methods": ["single_view", "bayes", "max"], "resolutions": [0.02, 0.04],
                            "builders": builders, "extra": {"mine": {"_target_": "pkg.Mine"}}})
    configs = map_configs(cfg)
    assert list(configs) == ["single_view", "bayes_0.02", "bayes_0.04", "max_0.02", "max_0.04", "mine"]
    assert configs["max_0.04"].resolution == 0.04 and configs["mine"]._target_ == "pkg.Mine"
    with pytest.raises(ConfigError, match="unknown method 'tsdf'"):
        map_configs(OmegaConf.merge(cfg, {"methods": ["tsdf"]}))
    empty = OmegaConf.merge(cfg, {"methods": []})
    empty.extra = {}
    with pytest.raises(ConfigError, match="nothing to build"):
        map_configs(empty)


def test_score_2d_and_voxel_majority():
    score = Score2D()
    truth = torch.tensor([[1, 1, 2, 0]])
    score.add(torch.tensor([[1, 2, 0, 3]]), truth)
    m = score.metrics()
    assert m["coverage"] == pytest.approx(2 / 3) and m["overall_acc"] == pytest.approx(0.5)
    pts = torch.tensor([[0.001, 0.001, 0.001], [0.002, 0.0, 0.0], [0.003, 0.0, 0.0], [0.5, 0.5, 0.5]])
    centres, labels = voxel_majority(pts, torch.tensor([4, 4, 9, 2]), 0.01)
    assert sorted(labels.tolist()) == [2, 4]


# -- exports ---------------------------------------------------------------------------------------------------------
def small_map() -> VoxelMap:
    vm = VoxelMap(0.1, BayesFusion())
    gen = torch.Generator().manual_seed(2)
    pts = torch.randn(400, 3, generator=gen) * 0.3 + torch.tensor([0.0, 0.0, 1.5])
    vm.insert_scan(torch.zeros(3), pts, torch.softmax(torch.randn(400, 21, generator=gen), 1),
                 torch.rand(400, 3, generator=gen))
    return vm


def test_npz_and_ply_round_trip(tmp_path):
    vm = small_map()
    back = load_npz(save_npz(tmp_path / "m.npz", vm))
    for name in ("codes", "logodds", "sem_voxel", "cell_sem", "colour", "hits"):
        assert torch.equal(getattr(vm, name), getattr(back, name)), name
    assert torch.equal(vm.sem_state["log_probs"], back.sem_state["log_probs"])
    assert len(back) == len(vm) and torch.equal(back.logodds_at(vm.codes), vm.logodds)
    e = vm.elements()
    ply = read_ply(write_ply(tmp_path / "m.ply", e.positions, e.labels, e.colours, e.confidence))
    assert np.allclose(ply["x"], e.positions[:, 0].numpy(), atol=1e-6)
    assert (ply["label"] == e.labels.numpy()).all()
    with pytest.raises(DataError):
        load_npz(tmp_path / "absent.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes((tmp_path / "m.npz").read_bytes()[:200])
    with pytest.raises(DataError, match="truncated.npz: cannot be read as a semantic map"):
        load_npz(truncated)


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    vm = small_map()

    def broken(f, **arrays):
        f.write(b"PK partial")
        raise KeyboardInterrupt  # the user pressed Ctrl-C mid-write

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(KeyboardInterrupt):
        save_npz(tmp_path / "m.npz", vm)
    assert list(tmp_path.iterdir()) == []


def test_element_size_and_elements_agree():
    vm = small_map()
    e = vm.elements()
    assert e.size == pytest.approx(0.1)
    assert len(e) == e.labels.shape[0] == e.probs.shape[0] == int(vm.semantic_occupied()[0].numel())
    assert torch.allclose(e.probs.sum(dim=1), torch.ones(len(e)), atol=1e-5)
    assert torch.equal(e.labels, e.probs[:, 1:].argmax(dim=1) + 1)
    assert math.isclose(float(e.positions[:, 2].mean()), 1.5, abs_tol=0.2)
