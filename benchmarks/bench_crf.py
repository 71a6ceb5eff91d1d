"""Dense CRF at 640x480 with 21 labels, as a user runs it: a new real frame every call, I = 0, 1, 3, 5, the fast
backend (its default crf.downsample=2, with one thread, and with crf.downsample=1) against pydensecrf on the same
frames in the same run.

Frames: the 50 real 7-Scenes colour frames of ../shared/data (each call a different one, so the bilateral lattice
is built anew every call, as in a live run), with unaries shaped like a segmenter's upsampled 1/8 output
(semmap.refine.synthetic.coarse_probs of the real NYUv2 frame's ground truth, a new noise draw per frame). The
backends take turns on each frame (their order alternating) so that load from other jobs falls on both alike.
Figures: the median ms per frame of each backend, the median of the per-frame ratios pydensecrf / fast, the load
average beside them, and label agreement with pydensecrf (mean over frames). The accuracy gain of each backend is
measured on the NYUv2 frame against its own labels. Without ../shared/data, synthetic frames stand in.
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
FRAMES = 10        # new frames per I (the timed calls of each backend)
GOAL_RATIO = 5.0   # the speed issue's goal: the fast backend at 5x pydensecrf at I = 5 on new frames
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def label_frame():
    """(label (H,W), rgb uint8 (H,W,3), what) of the real NYUv2 frame, or a synthetic one without shared data."""
    if (SHARED / "nyudv2_multitask_refinenet").is_dir():
        from semmap.data.nyu import NYUDataset

        frame, what = NYUDataset(SHARED / "nyudv2_multitask_refinenet")[0], "NYUv2 frame (real)"
    else:
        from semmap.data.synthetic import SyntheticScenes

        frame, what = SyntheticScenes(progress=False)[0], "synthetic frame"
    rgb = (frame.rgb.permute(1, 2, 0) * 255).round().to(torch.uint8).contiguous()
    return frame.label, rgb, f"{what} {frame.scene}/{frame.frame_id}"


def new_frames(label: torch.Tensor, count: int) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], str]:
    """`count` (probs (C,H,W), rgb uint8 (H,W,3)) pairs, each of another real colour image at the label's size."""
    import cv2

    from semmap.utils.io import read_rgb

    H, W = label.shape
    paths = sorted((SHARED / "7scenes_tsdf_fusion_python" / "data").glob("frame-*.color.jpg"))
    if paths:
        step = max(1, len(paths) // count)
        images = [cv2.resize(read_rgb(p), (W, H), interpolation=cv2.INTER_AREA) for p in paths[::step][:count]]
        what = f"{len(images)} real 7-Scenes frames (every {step}th)"
    else:
        from semmap.data.synthetic import SyntheticScenes

        data = SyntheticScenes(progress=False, image_size=(H, W))
        images = [(data[i].rgb.permute(1, 2, 0) * 255).round().to(torch.uint8).numpy() for i in range(count)]
        what = f"{count} synthetic frames"
    frames = [(coarse_probs(label, seed=k), torch.from_numpy(image).contiguous()) for k, image in enumerate(images)]
    return frames, what


def timed(refine, probs, rgb, threads=None) -> tuple[float, torch.Tensor]:
    """(ms, refined probs) of one call, with torch's threads set to `threads` for it when given."""
    saved = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        start = time.perf_counter()
        out = refine(probs, rgb)
        return 1000 * (time.perf_counter() - start), out
    finally:
        torch.set_num_threads(saved)


def accuracy(pred, label) -> float:
    keep = label > 0
    return float((pred == label)[keep].float().mean())


def run() -> dict:
    label, nyu_rgb, label_source = label_frame()
    frames, frame_source = new_frames(label, FRAMES + 1)
    warm, frames = frames[-1], frames[:-1]  # the warm-up frame is never timed
    threads = torch.get_num_threads()
    result = {"frames": frame_source, "unaries": f"coarse_probs of the {label_source} ground truth",
              "image_size": list(label.shape), "labels": int(frames[0][0].shape[0]), "threads": threads,
              "iterations": list(ITERATIONS), "frames_per_iteration": len(frames), "ms": {}, "ratio": {},
              "ratio_1thread": {}, "ratio_every_pixel": {},
              "agreement": {}, "agreement_every_pixel": {}, "acc_gain": {"pydensecrf": {}, "fast": {}}, "load_average": {}}
    cold = FastDenseCRF(iterations=5)
    result["fast_cold_ms"] = timed(cold, *frames[0])[0]  # builds the spatial kernel of this image size
    names = ("pydensecrf", "fast", "fast_1thread", "fast_every_pixel")
    ms = {name: {} for name in names}
    nyu_probs = coarse_probs(label, seed=0)
    base = labels(nyu_probs)
    for I in ITERATIONS:
        variants = {"pydensecrf": (PyDenseCRF(iterations=I), None), "fast": (FastDenseCRF(iterations=I), None),
                    "fast_1thread": (FastDenseCRF(iterations=I), 1),
                    "fast_every_pixel": (FastDenseCRF(iterations=I, downsample=1), None)}
        for refine, t in variants.values():  # one warm-up call each, on a frame not timed below
            timed(refine, *warm, threads=t)
        times = {name: [] for name in names}
        agree, agree_every_pixel = [], []
        for k, (probs, rgb) in enumerate(frames):
            order = names if k % 2 == 0 else names[::-1]
            outs = {}
            for name in order:
                refine, t = variants[name]
                elapsed, outs[name] = timed(refine, probs, rgb, threads=t)
                times[name].append(elapsed)
            reference = labels(outs["pydensecrf"])
            agree.append(float((reference == labels(outs["fast"])).float().mean()))
            agree_every_pixel.append(float((reference == labels(outs["fast_every_pixel"])).float().mean()))
        for name in names:
            ms[name][I] = statistics.median(times[name])
        result["ratio"][I] = statistics.median(p / f for p, f in zip(times["pydensecrf"], times["fast"]))
        result["ratio_1thread"][I] = statistics.median(p / f for p, f in zip(times["pydensecrf"],
                                                                             times["fast_1thread"]))
        result["ratio_every_pixel"][I] = statistics.median(p / f for p, f in zip(times["pydensecrf"],
                                                                                 times["fast_every_pixel"]))
        result["agreement"][I] = statistics.fmean(agree)
        result["agreement_every_pixel"][I] = statistics.fmean(agree_every_pixel)
        result["load_average"][I] = os.getloadavg()[0]
        for name in ("pydensecrf", "fast"):
            refined = labels(variants[name][0](nyu_probs, nyu_rgb))
            result["acc_gain"][name][I] = accuracy(refined, label) - accuracy(base, label)
    result["ms"] = ms
    result["goal_ratio_I5"] = GOAL_RATIO
    result["meets_goal_I5"] = result["ratio"][5] >= GOAL_RATIO and result["agreement"][5] >= 0.99
    summary = [f"{frame_source} at {label.shape[1]}x{label.shape[0]}, {result['labels']} labels, unaries from the "
               f"{label_source} ground truth; torch threads {threads}",
               f"median ms per new frame ({len(frames)} frames per I, backends in turn)  I: "
               + "  ".join(f"{I:>7d}" for I in ITERATIONS)]
    for name in names:
        summary.append(f"  {name:>14s}: " + "  ".join(f"{ms[name][I]:7.1f}" for I in ITERATIONS))
    summary.append("  pydensecrf / fast (median of per-frame ratios, torch's threads): "
                   + "  ".join(f"I={I}: {result['ratio'][I]:.2f}x" for I in ITERATIONS if I > 0)
                   + "; with crf.threads=1: "
                   + "  ".join(f"I={I}: {result['ratio_1thread'][I]:.2f}x" for I in ITERATIONS if I > 0)
                   + "; crf.downsample=1: "
                   + "  ".join(f"I={I}: {result['ratio_every_pixel'][I]:.2f}x" for I in ITERATIONS if I > 0))
    summary.append("  agreement with pydensecrf: " + "  ".join(f"{100 * result['agreement'][I]:.2f}%"
                                                             for I in ITERATIONS)
                   + "; crf.downsample=1: " + "  ".join(f"{100 * result['agreement_every_pixel'][I]:.2f}%"
                                                       for I in ITERATIONS))
    summary.append("  accuracy gain on the NYUv2 frame, points: pydensecrf "
                   + " ".join(f"{100 * v:+.2f}" for v in result["acc_gain"]["pydensecrf"].values())
                   + " | fast " + " ".join(f"{100 * v:+.2f}" for v in result["acc_gain"]["fast"].values()))
    summary.append("  load average (1 min) after each I: "
                   + " ".join(f"{v:.2f}" for v in result["load_average"].values())
                   + f"; first fast call (builds the spatial kernel) {result['fast_cold_ms']:.0f} ms")
    summary.append(f"goal at I=5: {GOAL_RATIO:.0f}x pydensecrf at >= 99% agreement: "
                   + ("met" if result["meets_goal_I5"] else f"not met ({result['ratio'][5]:.2f}x)"))
    result["summary"] = summary
    return result
