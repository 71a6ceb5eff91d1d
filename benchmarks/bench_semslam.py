"""One Sem-SLAM mapping iteration at the default sizes (configs/mapper/default.yaml), split into its stages.

A field over a 6 x 5 x 3 m room (mapper.field as configured: its grids, scales and widths), trained on real
rays: each iteration draws a new batch of patches from the frames of a synthetic scene, so nothing is cached
between calls. Stages: sampling (patches, rays and sample depths), grid lookup (the multi-scale planes and the shape tokens), attention
(the fusion), decoding (the heads), rendering (densities, weights, compositing and the losses), backward and the
optimiser step. The figures are medians over ITERATIONS iterations after WARMUP, with the load average beside
them; the goal of the field issue is a whole iteration under 100 ms on the CPU. Each size is timed eagerly and
with mapper.compile=true (the networks through torch.compile; the time of the first, compiling call beside). Timed at the fitting sizes
(mapper.patches rays with mapper.sampling's samples, train.py experiment=semslam), at the online mapping sizes
(mapper.mapping, evaluate.py task=semslam), and at SNI-SLAM's 4000 pixels with its 32 + 8 samples; also the
rendering of one 160x120 view without depth.
"""

from __future__ import annotations

import os
import statistics
import time

import torch

WARMUP, ITERATIONS = 3, 15


def mapper_config():
    """The run's mapper settings as evaluate.py task=semslam composes them."""
    from benchmarks.config import composed

    return composed("evaluate", ["task=semslam"]).mapper


def run() -> dict:
    from hydra.utils import instantiate

    from semmap.data.synthetic import SyntheticScenes
    from semmap.labels import GroundTruthLabels
    from semmap.neural.batch import FieldView, sample_patches
    from semmap.neural.evaluate import resized_view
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
    m = mapper_config()
    field = instantiate(m.field)(lo=[0.0, 0.0, 0.0], hi=[6.0, 5.0, 3.0], num_classes=21, feature_dim=0)
    sampling, weights = Sampling(**m.sampling), LossWeights()
    fit_patches, map_patches, patch = int(m.patches), int(m.mapping.patches), int(m.patch_size)
    online = Sampling(**{**m.sampling, "stratified": m.mapping.stratified, "surface": m.mapping.surface})
    sni = Sampling(**{**m.sampling, "stratified": 32, "surface": 8})
    optimizer = make_optimizer(field, 0.01, 0.001)
    generator = torch.Generator().manual_seed(0)

    def iteration(field, optimizer, patches: int, sampling: Sampling) -> dict[str, float]:
        times, t = {}, time.perf_counter()
        shape, fusion, decoders = field.networks  # compiled ones with mapper.compile

        def lap(name):
            nonlocal t
            now = time.perf_counter()
            times[name] = times.get(name, 0.0) + (now - t) * 1000
            t = now

        batch = sample_patches(views, patches, patch, generator)
        near, far = box_range(batch.origins, batch.dirs, field.lo, field.hi, sampling.near)
        ts = ray_samples(near, torch.maximum(far, near + 1e-3), batch.depth, sampling.stratified, sampling.surface,
                         sampling.band, generator)
        R, S = ts.shape
        points = (batch.origins[:, None] + ts[..., None] * batch.dirs[:, None]).reshape(-1, 3)
        lap("sampling")
        tokens = (*field.grid_tokens(points), shape(normalise(points, field.lo, field.hi)))
        lap("grid_lookup")
        g = fusion(*tokens)
        lap("attention")
        out = decoders(g)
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

    def medians(patches: int, sampling: Sampling, field=field, optimizer=optimizer) -> dict[str, float]:
        runs = [iteration(field, optimizer, patches, sampling) for _ in range(WARMUP + ITERATIONS)][WARMUP:]
        return {k: round(statistics.median(r[k] for r in runs), 1) for k in runs[0]}

    load_before = os.getloadavg()
    default = medians(fit_patches, sampling)  # mapper.patches patches of patch_size^2 rays
    mapping = medians(map_patches, online)  # the online loop's mapping (mapper.mapping)
    sni_patches = round(4000 / patch ** 2)
    sni_ms = medians(sni_patches, sni)  # SNI-SLAM's 4000 pixels, 32 + 8 samples
    view = views[1]
    t0 = time.perf_counter()
    render_view(field, view.K, view.T_wc, 120, 160, sampling)
    render_ms = (time.perf_counter() - t0) * 1000
    torch.manual_seed(0)  # mapper.compile=true: the same sizes with the networks compiled
    fast = instantiate(m.field)(lo=[0.0, 0.0, 0.0], hi=[6.0, 5.0, 3.0], num_classes=21, feature_dim=0)
    fast.compile_networks()
    fast_optimizer = make_optimizer(fast, 0.01, 0.001)
    t0 = time.perf_counter()
    iteration(fast, fast_optimizer, fit_patches, sampling)  # the first call compiles the training graphs
    compile_s = time.perf_counter() - t0
    compiled = medians(fit_patches, sampling, fast, fast_optimizer)
    compiled_mapping = medians(map_patches, online, fast, fast_optimizer)
    load_after = os.getloadavg()
    params = sum(p.numel() for p in field.parameters())
    def line(name: str, rays: int, s: Sampling, ms: dict[str, float]) -> str:
        return (f"{name}, {rays} rays x {s.stratified + s.surface} samples: median {ms['total']:.0f} ms (goal 100 ms: "
                f"{ms['total'] / 100:.2f}x) - " + ", ".join(f"{k} {v:.0f}" for k, v in ms.items() if k != "total"))

    rays = patch * patch
    summary = [line("fitting iteration (experiment=semslam)", fit_patches * rays, sampling, default),
               line("online mapping iteration (task=semslam)", map_patches * rays, online, mapping),
               line("with mapper.compile=true, fitting", fit_patches * rays, sampling, compiled),
               line("with mapper.compile=true, online mapping", map_patches * rays, online, compiled_mapping)
               + f" (the first call compiled for {compile_s:.0f} s)",
               f"at SNI-SLAM's 4000 pixels and 32 + 8 samples: {sni_ms['total']:.0f} ms;  one 160x120 view rendered "
               f"without depth: {render_ms / 1000:.1f} s;  field {params / 1e6:.2f} M parameters (the paper's Table 3: 8.2 M)",
               f"load average {load_before[0]:.2f} -> {load_after[0]:.2f}, torch threads {torch.get_num_threads()}"]
    return {"rays_default": fit_patches * rays, "samples_default": sampling.stratified + sampling.surface,
            "ms_default": default, "rays_mapping": map_patches * rays,
            "samples_mapping": online.stratified + online.surface, "ms_mapping": mapping,
            "rays_sni_slam": sni_patches * rays, "ms_sni_slam": sni_ms, "ms_default_compiled": compiled,
            "ms_mapping_compiled": compiled_mapping, "compile_s": round(compile_s, 1),
            "render_view_160x120_ms": round(render_ms, 1), "params": params, "goal_ms": 100,
            "load_average": [round(load_before[0], 2), round(load_after[0], 2)], "summary": summary}
