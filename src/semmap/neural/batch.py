"""Training views of a field and the pixel patches drawn from them for each optimisation step."""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import Tensor

from semmap.neural.rays import pixel_rays_world
from semmap.utils.probabilities import predicted_labels


@dataclass
class FieldView:
    """One posed frame as the field sees it: rgb (3,H,W) in [0,1], depth (H,W) metres (0 = none), probs (C,H,W)
    the label source's probabilities, labelled (H,W) bool, features (F,H,W) or None, K (3,3), T_wc (4,4),
    truth (H,W) int64 ground-truth labels or None (evaluation only), name: scene/frame id."""

    rgb: Tensor
    depth: Tensor
    probs: Tensor
    labelled: Tensor
    K: Tensor
    T_wc: Tensor
    features: Tensor | None = None
    truth: Tensor | None = None
    name: str = ""


@dataclass
class RayBatch:
    """P patches of p x p pixels, rays in patch-major, row-major order (R = P*p*p): origins, dirs (R,3), rgb (R,3),
    depth (R,), probs (R,C), labels (R,) int64 (arg-max over classes 1..C-1, 0 where unlabelled), labelled (R,) bool,
    features (R,F) or None, patch: p, view (R,) int64: the index of each ray's view in the list it was drawn from."""

    origins: Tensor
    dirs: Tensor
    rgb: Tensor
    depth: Tensor
    probs: Tensor
    labels: Tensor
    labelled: Tensor
    features: Tensor | None
    patch: int
    view: Tensor | None = None


def sample_patches(views: list[FieldView], patches: int, size: int, generator: torch.Generator | None = None) -> RayBatch:
    """`patches` random p x p patches (p = size), each from a random view, as one batch of rays."""
    if not views:
        raise ValueError("no views to sample from")
    which = torch.randint(len(views), (patches,), generator=generator)
    parts = []
    for k in which.unique().tolist():
        view = views[k]
        H, W = view.depth.shape
        n = int((which == k).sum())
        v0 = torch.randint(0, H - size + 1, (n,), generator=generator)
        u0 = torch.randint(0, W - size + 1, (n,), generator=generator)
        dv, du = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
        v = (v0[:, None, None] + dv).reshape(-1)
        u = (u0[:, None, None] + du).reshape(-1)
        uv = torch.stack([u, v], dim=1).to(torch.float32)
        origins, dirs = pixel_rays_world(view.K, view.T_wc, uv)
        probs = view.probs[:, v, u].T
        labelled = view.labelled[v, u]
        labels = torch.where(labelled, predicted_labels(probs, dim=1), torch.zeros_like(v))
        features = None
        if view.features is not None:
            features = view.features[:, v, u].T
        parts.append((origins, dirs, view.rgb[:, v, u].T, view.depth[v, u], probs, labels, labelled, features,
                      torch.full_like(v, k)))
    cat = [torch.cat([p[i] for p in parts]) for i in range(7)]
    features = torch.cat([p[7] for p in parts]) if parts[0][7] is not None else None
    return RayBatch(*cat, features=features, patch=size, view=torch.cat([p[8] for p in parts]))


def in_world(batch: RayBatch, poses: Tensor) -> RayBatch:
    """A batch drawn in its views' camera frames with each ray moved to the world by its view's pose, poses (V,4,4)
    (differentiable in the poses; one view: poses (1,4,4))."""
    T = poses[batch.view]
    return replace(batch, origins=T[:, :3, 3], dirs=(T[:, :3, :3] @ batch.dirs[:, :, None])[:, :, 0])
