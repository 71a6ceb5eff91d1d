"""The compiled ray loop marks exactly the voxels of the tensor traversal, with and without skipped slabs."""

from __future__ import annotations

import pytest
import torch

from semmap.geometry.ray_traversal import _box_strides, _mark_rays_fast, mark_rays


@pytest.mark.parametrize("skip", [False, True])
def test_compiled_loop_marks_the_voxels_of_the_tensor_traversal(skip):
    gen = torch.Generator().manual_seed(7)
    a = torch.tensor([3.3, -2.7, 10.1], dtype=torch.float64)
    b = a + torch.randn(4000, 3, generator=gen, dtype=torch.float64) * 25
    b[:20] = a + torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64) * torch.arange(1, 21)[:, None]  # on voxel planes
    b[20:40, 1] = a[1]  # rays in a plane of constant y
    ka, kb = torch.floor(a).long(), torch.floor(b).long()
    keep = (kb != ka).any(1)  # scan_keys casts no ray that ends in the origin's voxel
    b, kb = b[keep], kb[keep]
    lo, hi = torch.minimum(kb.amin(0), ka), torch.maximum(kb.amax(0), ka)
    strides, cells = _box_strides(lo, hi)
    first = torch.randint(-1, 30, (len(b),), generator=gen) if skip else None
    ours, theirs = torch.zeros(cells, dtype=torch.bool), torch.zeros(cells, dtype=torch.bool)
    visits = mark_rays(ours, a, b, ka, kb, lo, strides, first)
    _mark_rays_fast(theirs, a, b, ka, kb, lo, strides, first)
    assert int(theirs.sum()) > 50000 and torch.equal(ours, theirs)
    assert visits >= int(ours.sum())
