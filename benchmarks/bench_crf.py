"""Dense CRF at 640x480 with 21 labels: ms for I = 0, 1, 3, 5 of pydensecrf and the fast backend, in one run.

The frame is a real NYUv2 frame (../shared/data) with unaries made from its ground truth (coarse, blurred and
corrupted near edges), or a synthetic frame where the shared data is absent. Times are minima (`ms_min`) and
medians (`ms`) of repeated calls on warm refiners, the variants taking turns so that load from other jobs on a
shared machine falls on all alike (the fast backend keeps its spatial kernel per image size; its first call,
which builds it, is `fast_cold_ms`). The fast backend is timed with torch's threads and with one thread, and on
the GPU when there is one. Agreement: pixels with the same refined label as pydensecrf's.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import torch

from semmap.refine import FastDenseCRF, PyDenseCRF, labels
from semmap.refine.synthetic import coarse_probs

ITERATIONS = (0, 1, 3, 5)
REPEATS = 7
GOAL_MS = 300.0
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "nyudv2_multitask_refinenet"


def load_frame():
    if SHARED.is_dir():
        from semmap.data.nyu import NYUDataset

        frame, source = NYUDataset(SHARED)[0], "NYUv2 frame (real), unaries from its ground truth"
    else:
        from semmap.data.synthetic import SyntheticScenes

        frame, source = SyntheticScenes(progress=False)[0], "synthetic frame, unaries from its ground truth"
    rgb = (frame.rgb.permute(1, 2, 0) * 255).round().to(torch.uint8).contiguous()
    return coarse_probs(frame.label, seed=0), rgb, frame.label, f"{source}: {frame.scene}/{frame.frame_id}"


def one_call(refine, probs, rgb, threads=None, sync=None) -> tuple[float, torch.Tensor]:
    """(ms, refined probs) of one call, with torch's threads set to `threads` for it when given."""
    saved = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        if sync:
            sync()
        start = time.perf_counter()
        out = refine(probs, rgb)
        if sync:
            sync()
        return 1000 * (time.perf_counter() - start), out
    finally:
        torch.set_num_threads(saved)


def interleaved(variants: dict, probs, rgb) -> tuple[dict, dict, dict]:
    """Time each variant {name: (refine, threads)} REPEATS times, taking turns so that load from other jobs
    falls on all alike, after one warm-up call each. -> (median ms, min ms, last output) by name."""
    times = {name: [] for name in variants}
    outs = {}
    for name, (refine, threads) in variants.items():
        one_call(refine, probs, rgb, threads)
    for _ in range(REPEATS):
        for name, (refine, threads) in variants.items():
            ms, outs[name] = one_call(refine, probs, rgb, threads)
            times[name].append(ms)
    return ({k: statistics.median(v) for k, v in times.items()}, {k: min(v) for k, v in times.items()}, outs)


def accuracy(pred, label) -> float:
    keep = label > 0
    return float((pred == label)[keep].float().mean())


def run() -> dict:
    probs, rgb, label, source = load_frame()
    threads = torch.get_num_threads()
    base_acc = accuracy(labels(probs), label)
    result = {"frame": source, "image_size": list(rgb.shape[:2]), "labels": probs.shape[0], "threads": threads,
              "load_average_at_start": list(os.getloadavg()),
              "iterations": list(ITERATIONS), "repeats": REPEATS, "ms": {}, "ms_min": {}, "agreement": {},
              "acc_gain": {"pydensecrf": {}, "fast": {}}}
    ms = {"pydensecrf": {}, "fast": {}, "fast_1thread": {}}
    ms_min = {k: {} for k in ms}
    cold = FastDenseCRF(iterations=5)
    start = time.perf_counter()
    cold(probs, rgb)
    result["fast_cold_ms"] = 1000 * (time.perf_counter() - start)
    for I in ITERATIONS:
        med, low, outs = interleaved({"pydensecrf": (PyDenseCRF(iterations=I), None),
                                      "fast": (FastDenseCRF(iterations=I), None),
                                      "fast_1thread": (FastDenseCRF(iterations=I), 1)}, probs, rgb)
        for name in med:
            ms[name][I], ms_min[name][I] = med[name], low[name]
        lr, lf = labels(outs["pydensecrf"]), labels(outs["fast"])
        ref = outs["pydensecrf"]
        result["agreement"][I] = float((lr == lf).float().mean())
        result["acc_gain"]["pydensecrf"][I] = accuracy(lr, label) - base_acc
        result["acc_gain"]["fast"][I] = accuracy(lf, label) - base_acc
    if torch.cuda.is_available():
        ms["fast_cuda"], ms_min["fast_cuda"] = {}, {}
        gpu_probs, gpu_rgb = probs.cuda(), rgb.cuda()
        for I in ITERATIONS:
            crf = FastDenseCRF(iterations=I, device="cuda")
            one_call(crf, gpu_probs, gpu_rgb, sync=torch.cuda.synchronize)
            runs = [one_call(crf, gpu_probs, gpu_rgb, sync=torch.cuda.synchronize) for _ in range(REPEATS)]
            ms["fast_cuda"][I], ms_min["fast_cuda"][I] = statistics.median(r[0] for r in runs), min(r[0] for r in runs)
            out = runs[-1][1]
        result["cuda_device"] = torch.cuda.get_device_name()
        result["agreement_cuda_I5"] = float((labels(out.cpu()) == labels(ref)).float().mean())
    result["ms"], result["ms_min"] = ms, ms_min
    best = {I: min(ms_min["fast"][I], ms_min["fast_1thread"][I]) for I in ITERATIONS}
    speedup = {I: ms_min["pydensecrf"][I] / best[I] for I in ITERATIONS if I > 0}
    result["speedup_fast_vs_pydensecrf"] = speedup  # best of the fast variants against pydensecrf, minima
    fast5 = best[5]
    result["goal_fast_I5_under_300ms"] = fast5 < GOAL_MS
    summary = [f"{source}, {rgb.shape[1]}x{rgb.shape[0]}, {probs.shape[0]} labels, torch threads {threads}, "
               f"load average at start {result['load_average_at_start'][0]:.2f} (other jobs on the machine)",
               "ms, min (median) of %d interleaved calls  I: " % REPEATS + "  ".join(f"{I:>15d}" for I in ITERATIONS)]
    for name, by_i in ms.items():
        summary.append(f"  {name:>14s}: " + "  ".join(f"{ms_min[name][I]:7.1f} ({by_i[I]:6.1f})"
                                                      for I in ITERATIONS))
    summary.append("  agreement     : " + "  ".join(f"{100 * result['agreement'][I]:6.2f}%" for I in ITERATIONS))
    summary.append("  acc gain pts  : pydensecrf " + " ".join(f"{100 * v:+.2f}" for v in
                                                               result["acc_gain"]["pydensecrf"].values())
                   + " | fast " + " ".join(f"{100 * v:+.2f}" for v in result["acc_gain"]["fast"].values()))
    verdict = "under" if fast5 < GOAL_MS else "NOT under"
    summary.append(f"fast at I=5 (best of its thread settings, min): {fast5:.0f} ms ({verdict}"
                   f" the {GOAL_MS:.0f} ms goal), {speedup[5]:.2f}x pydensecrf; first call (builds the spatial kernel) "
                   f"{result['fast_cold_ms']:.0f} ms")
    if "fast_cuda" in ms:
        summary.append(f"fast on {result['cuda_device']}: I=5 {ms['fast_cuda'][5]:.1f} ms, "
                       f"agreement with pydensecrf {100 * result['agreement_cuda_I5']:.2f}%")
    result["summary"] = summary
    return result
