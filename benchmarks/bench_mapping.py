"""Map building speed and memory on real 7-Scenes frames, beside OctoMap (pyoctomap) in the same run.

- single-view projection: points/s of our unprojection (depth, K, T_wc -> world points), beside the
  foundation's generic unproject_depth + transform_points, each frame once (medians over the 30 frames);
- Bayesian map integration with free-space ray casting at 0.05 m and 0.02 m: points/s of OctoMap's
  insertPointCloud and of ours on the same points, origins, hit/miss and clamping (occupancy alone, exact and
  coherent ray casting; and the full semantic map with 21 class probabilities), and how far the occupied voxels
  agree with OctoMap's (intersection over union of the sets) after the whole sequence; REPEATS passes, each a
  whole sequence of frames no earlier pass saw, into new maps, scans interleaved so load hits all alike: the
  median pass counts (the fastest beside it);
- memory per occupied voxel with 21 classes (ours, and OctoMap's occupancy-only tree for scale).

One torch thread throughout: OctoMap is single-threaded, and on a shared 2-core machine more threads wait.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch

from semmap.data.frames import FramesDataset
from semmap.geometry.coherent_rays import CoherentRays
from semmap.geometry.projection import transform_points, unproject_depth, unproject_pixels
from semmap.geometry.scan import scan_keys
from semmap.geometry.voxel_keys import pack_keys
from semmap.mapping.export import octomap_leaves
from semmap.mapping.frames import depth_validity
from semmap.mapping.fusion import BayesFusion
from semmap.mapping.occupancy import OccupancyModel
from semmap.mapping.octree import prune
from semmap.mapping.voxel_map import VoxelMap

DATA = Path(os.environ.get("SEMMAP_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
RESOLUTIONS = (0.05, 0.02)
REPEATS = 3
PASS_FRAMES = [list(range(k, 50, 5)) for k in range(REPEATS)]  # per pass 10 of the 50 frames, none shared


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def load_scans(frames: list[int]):
    dataset = FramesDataset(DATA / "7scenes_tsdf_fusion_python" / "data")
    scans = []
    for i in frames:
        f = dataset[i]
        valid, _ = depth_validity(f.depth[0], 0.1, 10.0)
        points, _ = unproject_pixels(f.depth[0], f.K, f.T_wc, valid)
        scans.append({"frame": f, "valid": valid, "points": points, "origin": f.T_wc[:3, 3].to(torch.float32)})
    return scans


def bench_projection(sequences) -> dict:
    """Points/s of each frame of every pass projected once by each (new frames each call): the medians."""
    ours, generic = [], []
    for s in (s for scans in sequences for s in scans):
        f, valid = s["frame"], s["valid"]
        n = int(valid.sum())
        ours.append(n / timed(lambda: unproject_pixels(f.depth[0], f.K, f.T_wc, valid)))
        generic.append(n / timed(lambda: transform_points(f.T_wc, unproject_depth(f.depth[0], f.K)[valid])))
    ratio = [a / b for a, b in zip(ours, generic)]
    return {"frames": len(ours), "ours_points_per_s": float(np.median(ours)),
            "generic_points_per_s": float(np.median(generic)), "speedup_over_generic": float(np.median(ratio))}


def octomap_tree(resolution: float, occ: OccupancyModel):
    import pyoctomap

    tree = pyoctomap.OcTree(resolution)
    tree.setProbHit(occ.prob_hit)
    tree.setProbMiss(occ.prob_miss)
    tree.setClampingThresMin(occ.clamp_min)
    tree.setClampingThresMax(occ.clamp_max)
    return tree


def occupied_codes_octomap(tree) -> set:
    keys, occupied = octomap_leaves(tree)
    k = torch.from_numpy(keys[occupied])
    return set(pack_keys(k).tolist())


def occupied_codes(vm: VoxelMap) -> set:
    return set(vm.codes[vm.occupied_mask()].tolist())


def iou(a: set, b: set) -> float:
    return len(a & b) / max(1, len(a | b))


def compact_memory(scans, probs, rgb, resolution: float, rays: CoherentRays) -> dict:
    """Bytes per occupied voxel of the semantic map with its label state in float16, and keeping the top 4 classes
    (both maps take each scan's voxels from one ray cast)."""
    maps = {"float16": VoxelMap(resolution, BayesFusion(dtype="float16")),
            "top4_float16": VoxelMap(resolution, BayesFusion(dtype="float16", top_k=4))}
    for s, p, c in zip(scans, probs, rgb):
        f = s["frame"]
        starts = rays.starts(f.depth[0], s["valid"], resolution, float(f.K[0, 0]))[s["valid"]]
        keys = scan_keys(s["origin"], s["points"], resolution, ray_start=starts)
        for vm in maps.values():
            vm.apply(keys, p, c)
    return {name: vm.nbytes() / max(1, int(vm.occupied_mask().sum())) for name, vm in maps.items()}


def bench_integration(sequences, resolution: float) -> dict:
    """sequences: per pass a list of scans (load_scans) that no other pass has."""
    occ = OccupancyModel()
    rays = CoherentRays()  # the defaults of map.coherence
    gen = torch.Generator().manual_seed(0)
    passes = {"octomap": [], "exact": [], "coherent": [], "coherent_semantic": []}
    rates = {k: [] for k in passes}
    for scans in sequences:  # whole sequences of new frames, interleaved scan by scan
        probs = [torch.softmax(torch.randn(s["points"].shape[0], 21, generator=gen), 1) for s in scans]
        rgb = [s["frame"].rgb.reshape(3, -1).T[s["valid"].reshape(-1)] for s in scans]
        total_points = sum(s["points"].shape[0] for s in scans)
        tree = octomap_tree(resolution, occ)
        exact = VoxelMap(resolution, BayesFusion(), occ)
        coherent = VoxelMap(resolution, BayesFusion(), occ)
        semantic = VoxelMap(resolution, BayesFusion(), occ)
        seconds = dict.fromkeys(passes, 0.0)
        for s, p, c in zip(scans, probs, rgb):
            points, origin = s["points"], s["origin"]
            pts64, org64 = points.double().numpy(), origin.double().numpy()
            start = time.perf_counter()
            tree.insertPointCloud(pts64, org64)
            seconds["octomap"] += time.perf_counter() - start
            start = time.perf_counter()
            exact.insert_scan(origin, points)
            seconds["exact"] += time.perf_counter() - start
            f = s["frame"]
            start = time.perf_counter()
            coherent.insert_scan(origin, points, ray_start=rays.starts(f.depth[0], s["valid"], resolution,
                                                                     float(f.K[0, 0]))[s["valid"]])
            seconds["coherent"] += time.perf_counter() - start
            start = time.perf_counter()
            semantic.insert_scan(origin, points, p, c, ray_start=rays.starts(f.depth[0], s["valid"], resolution,
                                                                           float(f.K[0, 0]))[s["valid"]])
            seconds["coherent_semantic"] += time.perf_counter() - start
        for k, v in seconds.items():
            passes[k].append(v)
            rates[k].append(total_points / v)
    theirs = occupied_codes_octomap(tree)  # the last pass's maps from here on
    ratio = {k: [r / o for r, o in zip(rates[k], rates["octomap"])] for k in ("exact", "coherent", "coherent_semantic")}
    occupied = int(semantic.occupied_mask().sum())
    labelled = int(semantic.semantic_occupied()[0].numel())
    sem_bytes = sum(v.numel() * v.element_size() for v in semantic.sem_state.values()) + \
        semantic.colour.numel() * 4 + semantic.hits.numel() * 4 + semantic.sem_voxel.numel() * 4
    return {
        "resolution": resolution, "frames": len(scans), "passes": len(sequences),
        "points_per_s": {k: float(np.median(v)) for k, v in rates.items()},  # median pass
        "speedup_over_octomap": {k: float(np.median(v)) for k, v in ratio.items()},  # median pass, same-pass ratio
        "fastest_speedup_over_octomap": {k: max(v) for k, v in ratio.items()},
        "seconds_per_pass": passes, "points_per_s_per_pass": rates,
        "occupied_voxels": {"octomap": len(theirs), "exact": len(occupied_codes(exact)),
                            "coherent": len(occupied_codes(coherent))},
        "agreement_with_octomap": {"exact": iou(occupied_codes(exact), theirs),
                                   "coherent": iou(occupied_codes(coherent), theirs),
                                   "coherent_semantic": iou(occupied_codes(semantic), theirs)},
        "memory": {"bytes": semantic.nbytes(), "known_voxels": len(semantic), "cells": semantic.blocks.cells,
                   "occupied_voxels": occupied,
                   "compact_bytes_per_occupied_voxel": compact_memory(scans, probs, rgb, resolution, rays),
                   "labelled_voxels": labelled, "bytes_per_occupied_voxel": semantic.nbytes() / max(1, occupied),
                   "semantic_bytes_per_labelled_voxel": sem_bytes / max(1, semantic.num_semantic),
                   "octree_view_bytes": prune(semantic.keys(), semantic.logodds).nbytes(),
                   "octomap_bytes": tree.memoryUsage(),
                   "octomap_bytes_per_occupied_voxel": tree.memoryUsage() / max(1, len(theirs))},
    }


def run() -> dict:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    load_before = os.getloadavg()[0]
    try:
        sequences = [load_scans(frames) for frames in PASS_FRAMES]
        projection = bench_projection(sequences)
        integration = {f"{r:g}": bench_integration(sequences, r) for r in RESOLUTIONS}
    finally:
        torch.set_num_threads(threads)
    summary = [f"load average {load_before:.2f} at start, {os.getloadavg()[0]:.2f} at the end",
               f"single-view projection: {projection['ours_points_per_s'] / 1e6:.1f} M points/s "
               f"(generic unproject + transform: {projection['generic_points_per_s'] / 1e6:.1f} M points/s; "
               f"goal > 20 M/s)"]
    for key, r in integration.items():
        rate, speed, agree = r["points_per_s"], r["speedup_over_octomap"], r["agreement_with_octomap"]
        fast = r["fastest_speedup_over_octomap"]
        summary.append(f"{key} m: OctoMap insertPointCloud {rate['octomap'] / 1e6:.2f} M points/s; ours exact "
                       f"{rate['exact'] / 1e6:.2f} ({speed['exact']:.2f}x, occupied IoU {agree['exact']:.4f}), "
                       f"coherent {rate['coherent'] / 1e6:.2f} ({speed['coherent']:.2f}x, IoU {agree['coherent']:.4f}), "
                       f"with 21-class fusion {rate['coherent_semantic'] / 1e6:.2f} ({speed['coherent_semantic']:.2f}x)"
                       f"; median of {REPEATS} passes on new frames (fastest: exact {fast['exact']:.2f}x, coherent "
                       f"{fast['coherent']:.2f}x, with fusion {fast['coherent_semantic']:.2f}x); goal 2x exact, 5x "
                       f"coherent at IoU >= 0.99, 4x with fusion")
        mem = r["memory"]
        compact = mem["compact_bytes_per_occupied_voxel"]
        summary.append(f"{key} m memory: {mem['bytes_per_occupied_voxel']:.0f} B per occupied voxel with 21 classes in "
                       f"float32 (goal <= 300; all {mem['known_voxels']} known voxels in {mem['cells']} cells of 4^3 "
                       f"blocks and the block table counted; labels alone {mem['semantic_bytes_per_labelled_voxel']:.0f}"
                       f" B per labelled voxel), {compact['float16']:.0f} B in float16, {compact['top4_float16']:.0f} "
                       f"B keeping the top 4 classes; OctoMap occupancy only: "
                       f"{mem['octomap_bytes_per_occupied_voxel']:.0f} B per occupied voxel")
    return {"threads": 1, "frames": PASS_FRAMES, "load_average": [load_before, os.getloadavg()[0]], "projection": projection, "integration": integration,
            "summary": summary}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2, default=float))
    np.set_printoptions()
