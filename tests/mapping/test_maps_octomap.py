"""The voxel map against OctoMap (pyoctomap) on real 7-Scenes depth frames: occupancy, log-odds, pruned octree,
the .bt and .ot file round trips."""

from __future__ import annotations

import numpy as np
import pyoctomap
import pytest
import torch

from semmap.geometry.coherent_rays import CoherentRays
from semmap.geometry.projection import unproject_pixels
from semmap.geometry.voxel_keys import unpack_keys
from semmap.mapping.export import octomap_leaves, read_bt, write_bt
from semmap.mapping.frames import depth_validity
from semmap.mapping.fusion import BayesFusion
from semmap.mapping.octree import prune
from semmap.mapping.voxel_map import VoxelMap

RES = 0.05
FRAMES = (0, 12, 24)


def octomap_tree(resolution: float):
    """A default OcTree: our default sensor model is OctoMap's own, so nothing is set."""
    return pyoctomap.OcTree(resolution)


def scans(dataset):
    for i in FRAMES:
        f = dataset[i]
        valid, _ = depth_validity(f.depth[0], 0.1, 10.0)
        points, _ = unproject_pixels(f.depth[0], f.K, f.T_wc, valid)
        yield f, valid, points


@pytest.fixture(scope="module")
def built(seven_scenes):
    """The same three real frames in our map (exact and coherent ray casting) and in pyoctomap."""
    exact, coherent, tree = VoxelMap(RES, BayesFusion()), VoxelMap(RES, BayesFusion()), octomap_tree(RES)
    rays = CoherentRays()
    for f, valid, points in scans(seven_scenes):
        origin = f.T_wc[:3, 3]
        exact.insert_scan(origin, points)
        starts = rays.starts(f.depth[0], valid, RES, float(f.K[0, 0]))[valid]
        coherent.insert_scan(origin, points, ray_start=starts)
        tree.insertPointCloud(points.double().numpy(), origin.double().numpy())
    keys, occupied = octomap_leaves(tree)
    return exact, coherent, tree, keys, occupied


def key_set(keys) -> set:
    return set(map(tuple, keys.tolist() if isinstance(keys, torch.Tensor) else keys.tolist()))


def test_blocks_hold_the_real_scans_in_under_300_bytes_per_occupied_voxel(built, seven_scenes):
    """Three real frames at 0.05 m with 21 classes in float32: every known voxel, the unknown cells of their 4^3
    blocks and the block table counted."""
    exact = built[0]
    semantic = VoxelMap(RES, BayesFusion())
    gen = torch.Generator().manual_seed(0)
    for f, valid, points in scans(seven_scenes):
        semantic.insert_scan(f.T_wc[:3, 3], points, torch.softmax(torch.randn(len(points), 21, generator=gen), 1))
    stats = semantic.statistics()
    assert stats["known_voxels"] == len(exact) and stats["voxels"] == int(exact.occupied_mask().sum())
    assert stats["known_voxels"] <= stats["cells"] < 3 * stats["known_voxels"]
    assert 104 * stats["labelled_voxels"] < semantic.nbytes() < 300 * stats["voxels"]


@pytest.mark.slow
def test_occupancy_equals_octomap_on_real_frames(built):
    exact, _, tree, keys, occupied = built
    ours = exact.occupied_mask()
    assert key_set(exact.keys()[ours]) == key_set(keys[occupied])
    assert key_set(exact.keys()[~ours]) == key_set(keys[~occupied])
    # identical log-odds on the finest leaves (float32 arithmetic as OctoMap's)
    sample = exact.keys()[:: max(1, len(exact) // 3000)]
    theirs = []
    for k in sample.tolist():
        node = tree.search(tree.keyToCoord(k))
        theirs.append(node.getLogOdds())
    ours = exact.logodds_at((sample[:, 0] << 32) | (sample[:, 1] << 16) | sample[:, 2])
    assert np.array_equal(ours.numpy(), np.array(theirs, dtype=np.float32))


@pytest.mark.slow
def test_coherent_ray_casting_agrees_with_octomap(built):
    _, coherent, _, keys, occupied = built
    ours = key_set(coherent.keys()[coherent.occupied_mask()])
    theirs = key_set(keys[occupied])
    agreement = len(ours & theirs) / len(ours | theirs)
    assert agreement >= 0.99, agreement


@pytest.mark.slow
def test_pruned_octree_matches_octomap_counts(built):
    exact, _, tree, _, _ = built
    view = prune(exact.keys(), exact.logodds)
    assert view.leaves == tree.getNumLeafNodes()
    assert view.nodes == tree.size()
    assert abs(view.nbytes() - tree.memoryUsage()) < 1024  # OctoMap adds its tree object
    assert view.leaves < len(exact)  # uniform free space was pruned


@pytest.mark.slow
def test_bt_file_round_trips_through_pyoctomap(built, tmp_path):
    exact = built[0]
    path = write_bt(tmp_path / "map.bt", exact)
    assert path.stat().st_size > 0 and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    back = read_bt(path)
    assert back.getResolution() == pytest.approx(RES)
    keys, occupied = octomap_leaves(back)
    mask = exact.occupied_mask()
    assert key_set(keys[occupied]) == key_set(exact.keys()[mask])
    assert key_set(keys[~occupied]) == key_set(exact.keys()[~mask])
    # the binary file holds the max-likelihood map, pruned: as many leaves as our octree of it
    binary = torch.where(mask, torch.tensor(exact.occupancy.hi), torch.tensor(exact.occupancy.lo))
    assert prune(exact.keys(), binary).leaves == back.getNumLeafNodes()


def test_unreadable_bt_is_a_clear_error(tmp_path):
    from semmap.errors import DataError

    bad = tmp_path / "bad.bt"
    bad.write_bytes(b"not an octree")
    with pytest.raises(DataError, match="bad.bt"):
        read_bt(bad)
    with pytest.raises(DataError, match="not found"):
        read_bt(tmp_path / "absent.bt")


def test_keys_of_real_points_match_octomap(seven_scenes):
    f, valid, points = next(scans(seven_scenes))
    tree = octomap_tree(RES)
    sample = points[:: 997]
    from semmap.geometry.voxel_keys import coords_to_keys

    ours = coords_to_keys(sample, RES)
    theirs = [tuple(tree.coordToKey(p.double().numpy())) for p in sample]
    assert [tuple(k) for k in ours.tolist()] == [(k[0], k[1], k[2]) for k in theirs]
    assert unpack_keys((ours[:, 0] << 32) | (ours[:, 1] << 16) | ours[:, 2]).tolist() == ours.tolist()


def test_ot_file_holds_the_semantic_map_in_class_colours(seven_scenes, tmp_path):
    from semmap.classes import PALETTE
    from semmap.errors import DataError
    from semmap.mapping.export import read_ot, write_ot

    f, valid, points = next(scans(seven_scenes))
    height = points[:, 1].contiguous()  # a real scan labelled by height bands: classes 1 (low) .. 5 (high), a few left unlabelled
    band = torch.bucketize(height, torch.quantile(height, torch.tensor([0.2, 0.4, 0.6, 0.8])))
    probs = torch.nn.functional.one_hot(band + 1, 21).float() * 0.9 + 0.1 / 21
    vm = VoxelMap(RES, BayesFusion())
    vm.insert_scan(f.T_wc[:3, 3], points, probs, labelled=torch.arange(len(points)) % 7 != 0)
    path = write_ot(tmp_path / "map.ot", vm)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    back = read_ot(path)
    assert back.getResolution() == pytest.approx(RES)
    assert back.getClampingThresMin() == pytest.approx(vm.occupancy.clamp_min, abs=1e-6)
    centres, values = vm.centres().numpy(), vm.logodds.numpy()
    nodes = [back.search(c) for c in centres]
    assert all(n is not None for n in nodes)
    assert np.allclose([n.getLogOdds() for n in nodes], values, atol=1e-6)  # every known voxel at its log-odds
    e = vm.elements()
    assert len(e.labels) > 1000 and set(e.labels.tolist()) == {1, 2, 3, 4, 5}
    colours = np.array([back.search(c).getColor() for c in e.positions.numpy()])
    assert (colours == PALETTE[e.labels.numpy()]).all()  # each occupied labelled voxel in its class colour
    bad = tmp_path / "bad.ot"
    bad.write_bytes(b"# Octomap OcTree file\nnot a tree")
    with pytest.raises(DataError, match="bad.ot"):
        read_ot(bad)
    (tmp_path / "binary.ot").write_bytes(b"x")
    with pytest.raises(DataError, match="binary.ot: not an OctoMap .ot file"):
        read_ot(tmp_path / "binary.ot")
    with pytest.raises(DataError, match="not found"):
        read_ot(tmp_path / "absent.ot")
