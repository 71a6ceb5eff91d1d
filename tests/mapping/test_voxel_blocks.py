"""Voxel blocks: codes <-> cell indices against a dict, and the compact label state (float16, top-k) against the
full float32 Bayesian fusion."""

from __future__ import annotations

import math

import pytest
import torch

from semmap.geometry.voxel_keys import pack_keys, unpack_keys
from semmap.mapping.export import load_npz, save_npz
from semmap.mapping.fusion import BayesFusion
from semmap.mapping.voxel_blocks import VoxelBlocks
from semmap.mapping.voxel_map import VoxelMap


def test_cells_agree_with_a_dict_and_give_back_their_codes():
    gen = torch.Generator().manual_seed(0)
    blocks = VoxelBlocks(block_bits=2)
    reference: dict[int, int] = {}
    for _ in range(5):
        keys = torch.randint(30000, 30200, (5000, 3), generator=gen)
        codes = pack_keys(keys)
        cells = blocks.index(codes, insert=True)
        for code, cell in zip(codes.tolist(), cells.tolist()):
            assert reference.setdefault(code, cell) == cell
    assert len(set(reference.values())) == len(reference)  # one cell per voxel
    codes = torch.tensor(list(reference))
    assert torch.equal(blocks.codes(blocks.index(codes)), codes)
    assert blocks.cells == blocks.blocks * 64 and max(reference.values()) < blocks.cells
    corner = torch.tensor([[30000, 30000, 30000], [30003, 30003, 30003], [30004, 30000, 30000]])
    cells = blocks.index(pack_keys(corner), insert=True)
    assert cells[0] // 64 == cells[1] // 64 != cells[2] // 64  # 4^3 voxels to a block
    assert blocks.index(pack_keys(torch.tensor([[100, 100, 100]]))).tolist() == [-1]
    assert torch.equal(unpack_keys(blocks.codes(cells)), corner)


def measurements(n: int, C: int = 21, seed: int = 0) -> torch.Tensor:
    """A segmenter's noisy view of voxel i's class (i % 20 + 1): its logit 2 above the others', noise sd 2."""
    gen = torch.Generator().manual_seed(seed)
    logits = torch.randn(n, C, generator=gen) * 2
    logits[torch.arange(n), torch.arange(n) % 20 + 1] += 2
    return torch.softmax(logits, dim=1)


def fused(fusion: BayesFusion, steps: int = 6, n: int = 500) -> torch.Tensor:
    state = fusion.grow(fusion.init(0), n)
    slots = torch.arange(n)
    for t in range(steps):
        fusion.update(state, slots, measurements(n, seed=t))
    return fusion.probabilities(state)


def test_top_k_keeping_all_but_one_class_equals_the_full_fusion():
    full, top = fused(BayesFusion()), fused(BayesFusion(top_k=20))
    assert torch.allclose(full, top, atol=1e-4)  # the rest is 1 - sum of the kept, in float32


def test_float16_and_top_k_states_stay_close_to_float32():
    full = fused(BayesFusion())
    half = fused(BayesFusion(dtype="float16"))
    assert (half - full).abs().max() < 0.01
    assert (half[:, 1:].argmax(1) == full[:, 1:].argmax(1)).float().mean() > 0.99


def test_top_k_costs_accuracy_under_heavy_noise_less_as_k_grows():
    """Ten views this noisy: the full fusion gets 86% of the voxels right; keeping k classes loses some."""
    truth = torch.arange(500) % 20 + 1
    accuracy = {}
    for k in (None, 2, 4, 8):
        probs = fused(BayesFusion(dtype="float16", top_k=k), steps=10)
        assert torch.allclose(probs.sum(1), torch.ones(len(probs)), atol=1e-3)
        accuracy[k] = float((probs[:, 1:].argmax(1) + 1 == truth).float().mean())
    assert accuracy[2] < accuracy[4] < accuracy[8] <= accuracy[None] + 0.01
    assert accuracy[None] > 0.8 and accuracy[8] > accuracy[None] - 0.04 and accuracy[2] > 0.6
    assert BayesFusion(num_classes=3, top_k=4).top_k is None  # a small class set: every class kept
    state = BayesFusion(dtype="float16", top_k=4).init(3)
    assert state["log_probs"].dtype == torch.float16 and state["classes"].dtype == torch.uint8
    assert state["log_rest"].tolist() == pytest.approx([-math.log(21)] * 3, abs=1e-3)


@pytest.mark.parametrize("fusion", [BayesFusion(dtype="float16"), BayesFusion(dtype="float16", top_k=3)])
def test_compact_maps_save_and_load(tmp_path, fusion):
    gen = torch.Generator().manual_seed(2)
    vm = VoxelMap(0.1, fusion, block_bits=3)
    points = torch.randn(400, 3, generator=gen) * 0.3 + torch.tensor([0.0, 0.0, 1.5])
    vm.insert_scan(torch.zeros(3), points, torch.softmax(torch.randn(400, 21, generator=gen), 1))
    back = load_npz(save_npz(tmp_path / "m.npz", vm))
    assert back.fusion.dtype == "float16" and back.fusion.top_k == fusion.top_k and back.blocks.bits == 3
    assert torch.equal(back.codes, vm.codes) and torch.equal(back.elements().labels, vm.elements().labels)
    assert all(torch.equal(vm.sem_state[k], back.sem_state[k]) for k in vm.sem_state)


def test_a_version_1_map_file_still_loads(tmp_path):
    """Version 1 files (one voxel per hash entry) stored sem_index / sem_voxel as dense indices into `codes`."""
    import json

    import numpy as np

    gen = torch.Generator().manual_seed(4)
    vm = VoxelMap(0.1, BayesFusion())
    points = torch.randn(300, 3, generator=gen) * 0.3 + torch.tensor([0.0, 0.0, 1.5])
    vm.insert_scan(torch.zeros(3), points, torch.softmax(torch.randn(300, 21, generator=gen), 1))
    codes = vm.codes
    dense = {c: i for i, c in enumerate(codes.tolist())}
    sem_voxel = torch.tensor([dense[c] for c in vm.blocks.codes(vm.sem_voxel).tolist()])
    sem_index = torch.full((len(codes),), -1, dtype=torch.int32)
    sem_index[sem_voxel] = torch.arange(len(sem_voxel), dtype=torch.int32)
    meta = {"format": "semmap-voxel-map", "version": 1, "resolution": 0.1, "max_range": -1.0, "scans": 1,
            "fusion": "bayes", "num_classes": 21, "floor": 1e-4,
            "occupancy": {"prob_hit": 0.7, "prob_miss": 0.4, "clamp_min": 0.1192, "clamp_max": 0.971,
                          "occupancy_threshold": 0.5}}
    path = tmp_path / "v1.npz"
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), codes=codes.numpy(), logodds=vm.logodds.numpy(),
                        sem_index=sem_index.numpy(), sem_voxel=sem_voxel.numpy(), colour=vm.colour.numpy(),
                        hits=vm.hits.numpy(), state_log_probs=vm.sem_state["log_probs"].numpy())
    back = load_npz(path)
    assert len(back) == len(vm) and torch.equal(back.logodds_at(codes), vm.logodds)
    a, b = vm.elements(), back.elements()
    order_a, order_b = torch.argsort(vm.blocks.codes(vm.sem_voxel)), torch.argsort(back.blocks.codes(back.sem_voxel))
    assert torch.equal(vm.sem_state["log_probs"][order_a], back.sem_state["log_probs"][order_b])
    assert sorted(a.labels.tolist()) == sorted(b.labels.tolist()) and len(a.labels) > 10
