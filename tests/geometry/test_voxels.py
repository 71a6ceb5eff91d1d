"""Voxel keys, packed codes, the hash table and free-space ray traversal, against OctoMap (pyoctomap)."""

from __future__ import annotations

import numpy as np
import pyoctomap
import pytest
import torch
import torch.nn.functional as F

from semmap.geometry.coherent_rays import box_min, first_valid_of_blocks
from semmap.geometry.scan import scan_keys
from semmap.geometry.voxel_keys import TREE_MAX_VAL, coords_to_keys, keys_to_coords, pack_keys, unpack_keys
from semmap.mapping.voxel_table import VoxelHashTable

from ray_reference import ray_keys_reference


def octomap_key(tree, point) -> tuple[int, int, int]:
    k = tree.coordToKey(np.asarray(point, dtype=np.float64))
    return k[0], k[1], k[2]


def octomap_sets(tree) -> tuple[set, set]:
    """Occupied and free finest-level keys of a pyoctomap tree (pruned leaves expanded)."""
    from semmap.mapping.export import octomap_leaves

    keys, occupied = octomap_leaves(tree)
    return set(map(tuple, keys[occupied].tolist())), set(map(tuple, keys[~occupied].tolist()))


def as_set(codes: torch.Tensor) -> set:
    return set(map(tuple, unpack_keys(codes).tolist()))


@pytest.mark.parametrize("resolution", [0.02, 0.05, 0.1])
def test_keys_match_octomap(resolution):
    tree = pyoctomap.OcTree(resolution)
    gen = torch.Generator().manual_seed(1)
    points = (torch.rand(500, 3, generator=gen) - 0.5) * 20
    # values on and next to voxel boundaries
    points = torch.cat([points, torch.tensor([[0.0, -0.0, resolution], [-resolution, 2 * resolution, 1e-7],
                                              [-1e-7, 3.5 * resolution, -2.5 * resolution]])])
    ours = coords_to_keys(points, resolution)
    theirs = torch.tensor([octomap_key(tree, p.double().numpy()) for p in points.to(torch.float32)])
    assert torch.equal(ours, theirs)
    centres = keys_to_coords(ours, resolution)
    assert torch.equal(coords_to_keys(centres, resolution), ours)
    assert np.allclose(centres[0].numpy(), tree.keyToCoord(tree.coordToKey(points[0].double().numpy())))


def test_pack_unpack_round_trip_and_order():
    keys = torch.tensor([[0, 0, 0], [65535, 65535, 65535], [1, 2, 3], [32768, 32767, 40000]])
    assert torch.equal(unpack_keys(pack_keys(keys)), keys)
    lex = sorted(keys.tolist())
    assert unpack_keys(torch.sort(pack_keys(keys)).values).tolist() == lex


def test_hash_table_agrees_with_a_dict_through_rehashes():
    gen = torch.Generator().manual_seed(0)
    table = VoxelHashTable(16)
    reference: dict[int, int] = {}
    for _ in range(6):
        batch = torch.unique(torch.randint(0, 1 << 40, (20000,), generator=gen))
        batch = batch[torch.randperm(batch.numel(), generator=gen)]
        index = table.insert(batch)
        for code, i in zip(batch.tolist(), index.tolist()):
            assert reference.setdefault(code, i) == i
    assert len(table) == len(reference) and table.capacity >= 2 * len(reference)
    codes = torch.tensor(list(reference))
    assert torch.equal(table.lookup(codes), torch.tensor(list(reference.values())))
    assert torch.equal(table.codes[table.lookup(codes)], codes)
    absent = torch.tensor([(1 << 41) + 5, (1 << 42) + 7])
    assert table.lookup(absent).tolist() == [-1, -1]
    rebuilt = VoxelHashTable.from_codes(table.codes)
    assert torch.equal(rebuilt.lookup(codes), table.lookup(codes))


def test_ray_keys_reference_matches_octomap_compute_ray_keys_through_insertion():
    """A single ray inserted into pyoctomap frees exactly the keys of our DDA reference."""
    res = 0.05
    origin, end = np.array([0.013, -0.021, 0.4]), np.array([1.234, 0.987, -0.55])
    tree = pyoctomap.OcTree(res)
    tree.insertPointCloud(end[None].astype(np.float64), origin.astype(np.float64))
    occupied, free = octomap_sets(tree)
    assert occupied == {octomap_key(tree, end)}
    assert free == set(ray_keys_reference(origin, end, res))
    assert ray_keys_reference(origin, origin + 0.001, res) == []  # same voxel: nothing freed


@pytest.mark.parametrize("resolution", [0.03, 0.1])
def test_scan_keys_equal_octomap_insert_point_cloud(resolution):
    gen = torch.Generator().manual_seed(3)
    origin = torch.tensor([0.11, -0.07, 0.52])
    points = torch.randn(3000, 3, generator=gen) * 1.2 + torch.tensor([0.0, 0.0, 2.0])
    points[:5] = origin + 0.001  # rays that end in the origin's voxel
    keys = scan_keys(origin, points, resolution)
    tree = pyoctomap.OcTree(resolution)
    tree.insertPointCloud(points.double().numpy(), origin.double().numpy())
    occupied, free = octomap_sets(tree)
    assert as_set(keys.occupied) == occupied
    assert as_set(keys.free) == free
    assert not (as_set(keys.free) & as_set(keys.occupied))
    # every point knows its occupied voxel
    assert torch.equal(keys.occupied[keys.point_voxel], pack_keys(coords_to_keys(points, resolution)))
    # and our pure-Python DDA agrees with the vectorised traversal
    ref = set()
    for p in points[:300].numpy():
        ref |= set(ray_keys_reference(origin.numpy(), p, resolution))
    sub = scan_keys(origin, points[:300], resolution)
    assert as_set(sub.free) == ref - as_set(sub.occupied)


def test_max_range_truncates_rays_like_octomap():
    res, max_range = 0.05, 1.5
    gen = torch.Generator().manual_seed(5)
    origin = torch.tensor([0.0, 0.0, 0.0])
    points = torch.randn(1500, 3, generator=gen) * torch.tensor([0.6, 0.6, 0.4]) + torch.tensor([0, 0, 1.6])
    keys = scan_keys(origin, points, res, max_range=max_range)
    far = (points.norm(dim=1) > max_range)
    assert far.any() and (~far).any()
    assert (keys.point_voxel[far] == -1).all() and (keys.point_voxel[~far] >= 0).all()
    tree = pyoctomap.OcTree(res)
    tree.insertPointCloud(points.double().numpy(), origin.double().numpy(), max_range=max_range)
    occupied, free = octomap_sets(tree)
    assert as_set(keys.occupied) == occupied
    assert as_set(keys.free) == free


def test_origin_outside_the_tree_is_refused():
    from semmap.errors import SemmapError

    with pytest.raises(SemmapError, match=r"outside the octree at resolution 0.02 m .*655.36 m.*metres"):
        scan_keys(torch.tensor([1e4, 0.0, 0.0]), torch.zeros(3, 3), 0.02)


@pytest.mark.parametrize("r", [1, 3, 8])
def test_box_min_equals_min_pooling(r):
    gen = torch.Generator().manual_seed(r)
    image = torch.rand(37, 53, generator=gen) + 0.5
    reference = -F.max_pool2d(-F.pad(image[None, None], (r, r, r, r), value=0.0), 2 * r + 1, stride=1)[0, 0]
    assert torch.equal(box_min(image, r), reference)
    inside = -F.max_pool2d(-F.pad(image[None, None], (r, r, r, r), value=9.0), 2 * r + 1, stride=1)[0, 0]
    assert torch.equal(box_min(image, r, outside=9.0), inside)


def test_tree_offset_constant():
    assert TREE_MAX_VAL == 32768


def test_points_outside_the_tree_are_dropped_like_octomap():
    res = 0.001  # the 16-bit tree spans +-32.768 m
    gen = torch.Generator().manual_seed(7)
    origin = torch.tensor([0.0, 0.0, 0.0])
    points = torch.randn(400, 3, generator=gen) * 0.02 + torch.tensor([0.0, 0.0, 0.1])
    points[:7, 0] = 40.0  # beyond the tree along x
    keys = scan_keys(origin, points, res)
    assert (keys.point_voxel[:7] == -1).all() and (keys.point_voxel[7:] >= 0).all()
    assert keys.rays == 393
    tree = pyoctomap.OcTree(res)
    tree.insertPointCloud(points.double().numpy(), origin.double().numpy())
    occupied, free = octomap_sets(tree)
    assert as_set(keys.occupied) == occupied
    assert as_set(keys.free) == free


@pytest.mark.parametrize("shape, s", [((37, 53), 8), ((16, 24), 4), ((5, 3), 2)])
def test_first_valid_of_blocks_matches_a_loop(shape, s):
    gen = torch.Generator().manual_seed(s)
    valid = torch.rand(shape, generator=gen) > 0.6
    valid[:s, :s] = False  # one block with no valid pixel
    expected = []
    for r0 in range(0, shape[0], s):
        for c0 in range(0, shape[1], s):
            block = valid[r0:r0 + s, c0:c0 + s].nonzero()
            if block.numel():
                expected.append((r0 + int(block[0, 0]), c0 + int(block[0, 1])))
    rows, cols = first_valid_of_blocks(valid, s)
    assert sorted(zip(rows.tolist(), cols.tolist())) == sorted(expected)


def test_coherent_casting_traverses_one_ray_per_voxel_pair():
    res = 0.05
    gen = torch.Generator().manual_seed(11)
    origin = torch.tensor([0.01, 0.02, 0.0])
    points = torch.randn(2000, 3, generator=gen) * torch.tensor([0.5, 0.4, 0.1]) + torch.tensor([0, 0, 2.0])
    once = scan_keys(origin, points, res, ray_start=torch.zeros(2000))
    twice = scan_keys(origin, torch.cat([points, points]), res, ray_start=torch.zeros(4000))
    assert torch.equal(twice.free, once.free) and torch.equal(twice.occupied, once.occupied)
    assert twice.voxel_steps == once.voxel_steps  # the copies were not traversed
    # rays that share both end voxels are cast once: a subset of the exact free voxels, 96% of them here
    many = torch.cat([points, points + torch.rand(2000, 3, generator=gen) * 0.02])
    coherent = scan_keys(origin, many, res, ray_start=torch.zeros(4000))
    full = scan_keys(origin, many, res)
    assert coherent.voxel_steps < full.voxel_steps
    assert torch.equal(coherent.occupied, full.occupied)
    ours, theirs = set(coherent.free.tolist()), set(full.free.tolist())
    assert ours <= theirs and len(ours) >= 0.95 * len(theirs)


def test_large_boxes_find_point_voxels_by_binary_search(monkeypatch):
    import semmap.geometry.scan as scan

    gen = torch.Generator().manual_seed(13)
    origin = torch.tensor([0.0, 0.1, 0.0])
    points = torch.randn(800, 3, generator=gen) * 0.5 + torch.tensor([0.0, 0.0, 1.5])
    table = scan_keys(origin, points, 0.04)
    monkeypatch.setattr(scan, "RANK_TABLE_CELLS", 0)
    search = scan_keys(origin, points, 0.04)
    assert torch.equal(table.point_voxel, search.point_voxel) and torch.equal(table.free, search.free)
    assert torch.equal(search.occupied[search.point_voxel], pack_keys(coords_to_keys(points, 0.04)))
