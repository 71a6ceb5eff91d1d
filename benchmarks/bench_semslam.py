"""One Sem-SLAM mapping iteration at the default sizes (configs/mapper/default.yaml), split into its stages.

A field over a 6 x 5 x 3 m room (the default planes, scales and widths), trained on real rays: each iteration
draws a new batch of patches from the frames of a synthetic scene, so nothing is cached between calls. Stages:
sampling (patches, rays and sample depths), grid lookup (the multi-scale planes and the shape tokens), attention
(the fusion), decoding (the heads), rendering (densities, weights, compositing and the losses), backward and the
optimiser step. The figures are medians over ITERATIONS iterations after WARMUP, with the load average beside
them; the goal of the field issue is a whole iteration under 100 ms on the CPU. Also timed: an iteration at
SNI-SLAM's 4000 pixels, and the rendering of one 160x120 view without depth.
"""

from __future__ import annotations

import os
import statistics
import time

import torch

WARMUP, ITERATIONS = 3, 15


def run() -> dict:
    from semmap.data.synthetic import SyntheticScenes
    from semmap.labels import GroundTruthLabels
    from semmap.neural.batch import FieldView, sample_patches
    from semmap.neural.evaluate import resized_view
    from semmap.neural.field import SemanticField
    from semmap.neural.grids import normalise
    from semmap.neural.losses import LossWeights, loss_terms
    from semmap.neural.optimise import Sampling, make_optimizer, render_view
    from semmap.neural.rays import box_range, ray_samples
    from semmap.neural.render import composite, render_weights

    frames = SyntheticScenes(scenes=["scene0001_00"], every_n=3, progress=False)
    source = GroundTruthLabels()
    views = []
    for f in frames:
        p = source(f)
        views.append(resized_view(FieldView(f.rgb, f.depth[0], p.probs, p.labelled, f.intrinsics.K, f.T_wc,
                                            truth=f.label), 120, 160))
    field = SemanticField([0.0, 0.0, 0.0], [6.0, 5.0, 3.0], 21)
    sampling, weights = Sampling(), LossWeights()
    optimizer = make_optimizer(field, 0.01, 0.001)
    generator = torch.Generator().manual_seed(0)

    def iteration(patches: int) -> dict[str, float]:
        times, t = {}, time.perf_counter()

        def lap(name):
            nonlocal t
            now = time.perf_counter()
            times[name] = times.get(name, 0.0) + (now - t) * 1000
            t = now

        batch = sample_patches(views, patches, 8, generator)
        near, far = box_range(batch.origins, batch.dirs, field.lo, field.hi, sampling.near)
        ts = ray_samples(near, torch.maximum(far, near + 1e-3), batch.depth, sampling.stratified, sampling.surface,
                         sampling.band, generator)
        R, S = ts.shape
        points = (batch.origins[:, None] + ts[..., None] * batch.dirs[:, None]).reshape(-1, 3)
        lap("sampling")
        tokens = (field.geo(points), field.rgb(points), field.sem(points), field.shape(normalise(points, field.lo, field.hi)))
        lap("grid_lookup")
        g = field.fusion(*tokens)
        lap("attention")
        out = field.decoders(g)
        sdf = out["sdf"].reshape(R, S) * field.truncation
        lap("decoding")
        sigma_geo, sigma_sem = field.densities(sdf)
        w_geo, w_sem = render_weights(sigma_geo), render_weights(sigma_sem)
        rendered = {"rgb": composite(w_geo, out["rgb"].reshape(R, S, 3)), "depth": composite(w_geo, ts),
                    "sem": composite(w_sem, torch.softmax(out["sem"], -1).reshape(R, S, -1)), "sdf": sdf, "t": ts}
        terms = loss_terms(rendered, batch, weights, field.truncation)
        lap("rendering")
        optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        lap("backward")
        optimizer.step()
        lap("step")
        times["total"] = sum(times.values())
        return times

    def medians(patches: int) -> dict[str, float]:
        runs = [iteration(patches) for _ in range(WARMUP + ITERATIONS)][WARMUP:]
        return {k: round(statistics.median(r[k] for r in runs), 1) for k in runs[0]}

    load_before = os.getloadavg()
    default = medians(16)  # 16 patches of 8x8 = 1024 rays (mapper.patches)
    sni = medians(63)  # 63 patches of 8x8 = 4032 rays (SNI-SLAM's 4000 pixels)
    view = views[1]
    t0 = time.perf_counter()
    render_view(field, view.K, view.T_wc, 120, 160, sampling)
    render_ms = (time.perf_counter() - t0) * 1000
    load_after = os.getloadavg()
    params = sum(p.numel() for p in field.parameters())
    summary = [f"mapping iteration, 1024 rays x {sampling.stratified + sampling.surface} samples: median "
               f"{default['total']:.0f} ms (goal 100 ms; {default['total'] / 100:.1f}x over) - " +
               ", ".join(f"{k} {v:.0f}" for k, v in default.items() if k != "total"),
               f"at SNI-SLAM's 4000 pixels: {sni['total']:.0f} ms;  one 160x120 view rendered without depth: "
               f"{render_ms / 1000:.1f} s;  field {params / 1e6:.2f} M parameters (the paper's Table 3: 8.2 M)",
               f"load average {load_before[0]:.2f} -> {load_after[0]:.2f}, torch threads {torch.get_num_threads()}"]
    return {"rays_default": 1024, "ms_default": default, "rays_sni_slam": 4032, "ms_sni_slam": sni,
            "render_view_160x120_ms": round(render_ms, 1), "params": params, "goal_ms": 100,
            "load_average": [round(load_before[0], 2), round(load_after[0], 2)], "summary": summary}
