"""Segmenter speed and memory at 640x480: eager PyTorch vs onnxruntime (batch 1, 2 threads), torchvision's
LR-ASPP / DeepLabv3 MobileNetV3-Large (random weights) as references, training crops/s (224x224, batch 32),
peak memory, and achieved GFLOP/s against this machine's measured matrix-multiply rate.

Each measurement runs in a fresh process (so its peak resident memory is its own). Denormal floats are
flushed to zero in PyTorch and onnxruntime alike: random weights drive activations into the denormal range,
where x86 arithmetic is tens of times slower, which would measure the CPU's denormal path, not the models.
"""

from __future__ import annotations

import multiprocessing as mp
import resource
import statistics
import tempfile
import time
from pathlib import Path

THREADS = 2
FULL = (480, 640)
MODELS = {  # name -> (builder, kwargs); ours take 4 channels (RGB-D), the references 3 (RGB)
    "mobilenet_rgbd_w05": ("semmap.models.builders:mobilenet_rgbd", {"width_mult": 0.5}),
    "mobilenet_rgbd_w1": ("semmap.models.builders:mobilenet_rgbd", {"width_mult": 1.0}),
    "pspnet_mbv2": ("semmap.models.builders:pspnet_mobilenet_v2", {}),
    "pspnet50": ("semmap.models.builders:pspnet_resnet50", {}),
    "lraspp_mobilenet_v3_large": ("torchvision.models.segmentation:lraspp_mobilenet_v3_large",
                                  {"weights": None, "weights_backbone": None, "num_classes": 21}),
    "deeplabv3_mobilenet_v3_large": ("torchvision.models.segmentation:deeplabv3_mobilenet_v3_large",
                                     {"weights": None, "weights_backbone": None, "num_classes": 21}),
}
OURS = ("mobilenet_rgbd_w05", "mobilenet_rgbd_w1", "pspnet_mbv2", "pspnet50")


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: kilobytes


def _setup_torch():
    import torch

    torch.set_num_threads(THREADS)
    torch.set_flush_denormal(True)


def _time_ms(fn, min_reps: int = 3, min_seconds: float = 2.0, max_reps: int = 20, best: bool = True) -> float:
    """Best (default) or median wall time of fn() in ms after one warm-up call.

    The best of several runs: on a CPU shared with other jobs, OpenMP threads that lose their core for a
    moment make single runs many times slower, and the fastest run is the one closest to the code's cost.
    """
    fn()
    times, start = [], time.perf_counter()
    while len(times) < min_reps or (time.perf_counter() - start < min_seconds and len(times) < max_reps):
        t = time.perf_counter()
        fn()
        times.append(1000 * (time.perf_counter() - t))
    return min(times) if best else statistics.median(times)


def _build(name: str):
    import importlib

    import torch

    target, kwargs = MODELS[name]
    module, fn = target.split(":")
    net = getattr(importlib.import_module(module), fn)(**kwargs).eval()
    if name in OURS:
        from semmap.models.inference import Predictor

        return Predictor(net).eval(), 4

    class Out(torch.nn.Module):  # torchvision's models return {'out': ...}; ONNX wants a tensor
        def __init__(self, net):
            super().__init__()
            self.net = net

        def forward(self, x):
            return self.net(x)["out"]

    return Out(net).eval(), 3


def _infer(name: str, size: tuple[int, int], onnx: bool) -> dict:
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    _setup_torch()
    base = _peak_mb()
    model, channels = _build(name)
    x = torch.rand(1, channels, *size) * 2 - 1
    with torch.no_grad():
        eager = _time_ms(lambda: model(x), min_reps=5, min_seconds=3.0 if name != "pspnet50" else 0.0)
        counter = FlopCounterMode(display=False)
        with counter:
            model(x)
    result = {"eager_ms": eager, "gflop": counter.get_total_flops() / 1e9, "peak_mb": _peak_mb() - base,
              "params_m": sum(p.numel() for p in model.parameters()) / 1e6}
    result["eager_gflops"] = result["gflop"] / (eager / 1000)
    if onnx:
        from semmap.export.onnx import export_onnx, ort_session

        with tempfile.TemporaryDirectory() as tmp:
            path = export_onnx(model, Path(tmp) / "model.onnx", torch.zeros(1, channels, 64, 64))
            session = ort_session(path, threads=THREADS, denormal_as_zero=True)
            feed = {"rgbd": x.numpy()}
            result["ort_ms"] = _time_ms(lambda: session.run(None, feed), min_reps=5,
                                        min_seconds=3.0 if name != "pspnet50" else 0.0)
        result["ort_gflops"] = result["gflop"] / (result["ort_ms"] / 1000)
        result["ort_speedup"] = eager / result["ort_ms"]
    return result


def _train(name: str, batch: int, crop: int = 224, steps: int = 3) -> dict:
    import torch
    import torch.nn.functional as F

    from semmap.lit.losses import weighted_cross_entropy

    _setup_torch()
    base = _peak_mb()
    model, channels = _build(name)
    net = model.net.train()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(batch, channels, crop, crop, generator=g) * 2 - 1
    y = torch.randint(0, 21, (batch, crop, crop), generator=g)
    weights = torch.ones(21)

    def step():
        out = net.forward_train(x)
        loss = weighted_cross_entropy(F.interpolate(out["out"], size=(crop, crop), mode="bilinear"), y, weights)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    ms = _time_ms(step, min_reps=steps, min_seconds=0.0, max_reps=steps)  # best of `steps` steps
    peak = _peak_mb() - base
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        step()
    gflops = counter.get_total_flops() / 1e9 / (ms / 1000)
    return {"batch": batch, "crop": crop, "step_ms": ms, "crops_per_s": batch / (ms / 1000), "peak_mb": peak,
            "gflops": gflops}


def _matmul_gflops(n: int = 2048) -> float:
    import torch

    _setup_torch()
    a, b = torch.randn(n, n), torch.randn(n, n)
    ms = _time_ms(lambda: a @ b, min_reps=5, min_seconds=2.0)
    return 2 * n ** 3 / (ms / 1000) / 1e9


def _call(fn, *args):
    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(fn, args)


def run() -> dict:
    print("matmul rate ...", flush=True)
    matmul = _call(_matmul_gflops)
    inference = {}
    for name in MODELS:
        print(f"inference {name} at {FULL[1]}x{FULL[0]} ...", flush=True)
        inference[name] = _call(_infer, name, FULL, True)
        inference[name]["eager_vs_matmul"] = inference[name]["eager_gflops"] / matmul
        inference[name]["ort_vs_matmul"] = inference[name]["ort_gflops"] / matmul
    print("inference mobilenet_rgbd_w05 at r=0.5 (320x240) ...", flush=True)
    half = _call(_infer, "mobilenet_rgbd_w05", (FULL[0] // 2, FULL[1] // 2), True)
    training = {}
    for name, batch in (("mobilenet_rgbd_w05", 32), ("mobilenet_rgbd_w1", 32), ("pspnet_mbv2", 32), ("pspnet50", 8)):
        print(f"training {name} batch {batch} ...", flush=True)
        training[name] = _call(_train, name, batch)
        training[name]["vs_matmul"] = training[name]["gflops"] / matmul
    lraspp = inference["lraspp_mobilenet_v3_large"]
    goals = {
        "ort_speedup_at_least_1.5": {n: inference[n]["ort_speedup"] >= 1.5 for n in OURS},
        "w05_r05_under_lraspp_full": {"eager": half["eager_ms"] < lraspp["eager_ms"],
                                      "onnxruntime": half["ort_ms"] < lraspp["ort_ms"]},
    }
    summary = [f"matrix multiply (2048^2 fp32, {THREADS} threads): {matmul:.1f} GFLOP/s"]
    summary.append(f"{'model (640x480, batch 1)':32s} {'eager ms':>9s} {'ORT ms':>8s} {'ORT x':>6s} {'GFLOP':>6s} "
                   f"{'eager GFLOP/s':>13s} {'% matmul':>8s} {'peak MB':>8s}")
    for name, r in inference.items():
        summary.append(f"{name:32s} {r['eager_ms']:9.1f} {r['ort_ms']:8.1f} {r['ort_speedup']:6.2f} {r['gflop']:6.1f} "
                       f"{r['eager_gflops']:13.1f} {100 * r['eager_vs_matmul']:8.1f} {r['peak_mb']:8.0f}")
    summary.append(f"mobilenet_rgbd_w05 at r=0.5 (320x240): eager {half['eager_ms']:.1f} ms, ORT {half['ort_ms']:.1f} ms "
                   f"vs LR-ASPP at 640x480 eager {lraspp['eager_ms']:.1f} ms, ORT {lraspp['ort_ms']:.1f} ms")
    for name, r in training.items():
        summary.append(f"training {name}: {r['crops_per_s']:.2f} crops/s (224x224, batch {r['batch']}), "
                       f"{r['gflops']:.1f} GFLOP/s ({100 * r['vs_matmul']:.0f}% of matmul), peak {r['peak_mb']:.0f} MB")
    summary.append(f"goals: {goals}")
    return {"threads": THREADS, "image_size": list(FULL), "matmul_gflops": matmul, "inference": inference,
            "mobilenet_rgbd_w05_r05": half, "training": training, "goals": goals, "summary": summary}
