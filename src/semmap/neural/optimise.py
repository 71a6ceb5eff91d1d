"""One optimisation step of the field on a batch of patches, whole-image rendering, and a plain fitting loop."""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import Tensor

from semmap.neural.batch import FieldView, RayBatch, sample_patches
from semmap.neural.field import SemanticField, render_rays
from semmap.neural.losses import LossWeights, loss_terms
from semmap.neural.rays import box_range, pixel_rays_world, ray_samples, stratified_depths
from semmap.neural.render import first_crossing


@dataclass(frozen=True)
class Sampling:
    """Samples per ray: `stratified` over the part of the ray inside the scene box and `surface` within
    +-`band` metres of the observed depth (SNI-SLAM: 32 + 8, band = truncation); `coarse` samples locate the
    surface when a view is rendered without depth, which then renders the `surface` samples around it and
    `render_stratified` over the whole ray (0: none, so the field's faint density in free space does not pull the
    rendered depth near); rays start at `near` metres."""

    stratified: int = 32
    surface: int = 8
    band: float = 0.06
    coarse: int = 64
    near: float = 0.1
    render_stratified: int = 0


def step_losses(field: SemanticField, batch: RayBatch, sampling: Sampling, weights: LossWeights,
                generator: torch.Generator | None = None) -> dict[str, Tensor]:
    """Render the batch's rays at jittered samples and return the loss terms (see losses.loss_terms). Rays whose
    observed surface lies beyond the field's box take no part in the colour, semantic, depth and feature terms."""
    near, far = box_range(batch.origins, batch.dirs, field.lo, field.hi, sampling.near)
    far = torch.maximum(far, near + 1e-3)
    outside = batch.depth > far  # the observed surface lies beyond the box: the field cannot hold it
    keep = None
    if bool(outside.any()):
        batch = replace(batch, depth=torch.where(outside, torch.zeros_like(batch.depth), batch.depth),
                        labelled=batch.labelled & ~outside)
        keep = ~outside
    t = ray_samples(near, far, batch.depth, sampling.stratified, sampling.surface, sampling.band, generator)
    rendered = render_rays(field, batch.origins, batch.dirs, t, weights.sem_moves_surface, weights.sem_trains_shared)
    return loss_terms(rendered, batch, weights, field.truncation, keep)


@torch.no_grad()
def render_view(field: SemanticField, K: Tensor, T_wc: Tensor, height: int, width: int, sampling: Sampling,
                chunk: int = 512) -> dict[str, Tensor]:
    """A whole camera image without depth: a coarse pass finds each ray's first surface (SDF sign change),
    then the near-surface samples around it (and `render_stratified` over the ray) are rendered. -> rgb (3,H,W),
    depth (H,W) metres (normalised by the opacity), probs (C,H,W), opacity (H,W), hit (H,W) bool (a surface was found).
    `chunk` rays at a time: 512 x 64 coarse samples keep the fused features at 16 MB; 4096 rays made 134 MB tensors,
    fresh pages from the system at each: a 160x120 view took 1.6x as long (the same images)."""
    if sampling.surface + sampling.render_stratified < 1:
        raise ValueError(f"Sampling(surface={sampling.surface}, render_stratified={sampling.render_stratified}): "
                         "a view would be rendered with no samples; give one of them at least 1")
    device = field.lo.device
    v, u = torch.meshgrid(torch.arange(height, device=device), torch.arange(width, device=device), indexing="ij")
    uv = torch.stack([u.reshape(-1), v.reshape(-1)], dim=1).to(torch.float32)
    origins, dirs = pixel_rays_world(K.to(device), T_wc.to(device), uv)
    outs = {"rgb": [], "depth": [], "sem": [], "opacity": [], "hit": []}
    for s in range(0, uv.shape[0], chunk):
        o, d = origins[s:s + chunk], dirs[s:s + chunk]
        near, far = box_range(o, d, field.lo, field.hi, sampling.near)
        inside = far > near
        far = torch.maximum(far, near + 1e-3)
        t = stratified_depths(near, far, o.shape[0], sampling.coarse, jitter=False, device=device)
        sdf = field((o[:, None] + t[..., None] * d[:, None]).reshape(-1, 3))["sdf"].reshape(t.shape)
        surface, found = first_crossing(t, sdf)
        found &= inside
        t = ray_samples(near, far, torch.where(found, surface, torch.zeros_like(surface)),
                        sampling.render_stratified, sampling.surface, sampling.band, jitter=False)
        r = render_rays(field, o, d, t)
        outs["rgb"].append(r["rgb"]), outs["sem"].append(r["sem"]), outs["opacity"].append(r["opacity"])
        outs["depth"].append(r["depth"] / r["opacity"].clamp_min(1e-6)), outs["hit"].append(found)
    C = field.num_classes
    return {"rgb": torch.cat(outs["rgb"]).T.reshape(3, height, width),
            "depth": torch.cat(outs["depth"]).reshape(height, width),
            "probs": torch.cat(outs["sem"]).T.reshape(C, height, width),
            "opacity": torch.cat(outs["opacity"]).reshape(height, width),
            "hit": torch.cat(outs["hit"]).reshape(height, width)}


def make_optimizer(field: SemanticField, grid_lr: float, network_lr: float) -> torch.optim.Optimizer:
    """Adam with one rate for the feature grids and one for the networks (SNI-SLAM's split). The fused kernel
    (one pass over each tensor instead of one per arithmetic step: 16 -> 4 ms for the default field's 4.5 M
    parameters on this CPU) where the parameters allow it."""
    groups = field.param_groups()
    params = list(field.parameters())
    fused = all(p.dtype == torch.float32 and p.device.type in ("cpu", "cuda") for p in params)
    return torch.optim.Adam([{"params": groups["grids"], "lr": grid_lr},
                             {"params": groups["networks"], "lr": network_lr}], fused=fused or None)


def fit_views(field: SemanticField, views: list[FieldView], iterations: int, optimizer: torch.optim.Optimizer,
              sampling: Sampling, weights: LossWeights, patches: int, patch_size: int,
              generator: torch.Generator | None = None) -> dict[str, float]:
    """`iterations` steps on patches drawn from `views`; returns the last step's terms as floats."""
    terms: dict[str, Tensor] = {}
    for _ in range(iterations):
        batch = sample_patches(views, patches, patch_size, generator)
        terms = step_losses(field, batch, sampling, weights, generator)
        optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        optimizer.step()
    return {k: float(v.detach()) for k, v in terms.items()}
