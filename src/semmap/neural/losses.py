"""The paper's loss terms (section 3.3) on a batch of rendered patches, and SNI-SLAM's SDF terms."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from kornia.metrics import ssim
from torch import Tensor

from semmap.neural.batch import RayBatch


@dataclass(frozen=True)
class LossWeights:
    """lambda_r, lambda_s, lambda_d, lambda_f of L = lr l_rgb + ls l_sem + ld l_depth + lf l_feat (the paper's
    Table 6 presets in configs/mapper/weights); ssim_rgb, ssim_sem the SSIM shares inside l_rgb and l_sem;
    ce_sem the weight of the cross-entropy inside l_sem; sdf the weight of the SDF and free-space terms (0: the
    paper's four terms alone); sem_moves_surface whether l_sem's gradient reaches the signed distance through the
    semantic density (True, as the paper renders; see field.render_rays); sem_trains_shared whether it trains the
    appearance, geometry and shape parts of the fused feature the semantic head reads (True, as the paper's one
    loss over shared features; False: only the semantic part h_sem)."""

    rgb: float = 0.3
    sem: float = 0.2
    depth: float = 0.4
    feat: float = 0.1
    ssim_rgb: float = 0.2
    ssim_sem: float = 0.2
    ce_sem: float = 1.0
    sdf: float = 1.0
    sem_moves_surface: bool = True
    sem_trains_shared: bool = True


def as_patches(values: Tensor, size: int) -> Tensor:
    """Rays of a RayBatch (R,D) -> patches (P,D,p,p)."""
    return values.reshape(-1, size, size, values.shape[-1]).permute(0, 3, 1, 2)


def l1_ssim(pred: Tensor, target: Tensor, size: int, share: float, mask: Tensor | None = None) -> Tensor:
    """(1 - share) L1 + share (1 - SSIM) on patches; pred, target (R,D) in [0,1]; mask (R,) limits the L1 and
    the SSIM to patches (and pixels) it keeps. SSIM with kornia, a 5x5 window on p x p patches."""
    if mask is None:
        mask = torch.ones(pred.shape[0], dtype=torch.bool, device=pred.device)
    if not bool(mask.any()):
        return pred.sum() * 0.0
    l1 = (pred - target).abs().mean(dim=1)[mask].mean()
    if share <= 0:
        return l1
    window = min(5, size if size % 2 else size - 1)
    full = mask.reshape(-1, size * size).all(dim=1)  # SSIM on the patches that are wholly kept
    if not bool(full.any()):
        return l1
    s = ssim(as_patches(pred, size)[full], as_patches(target, size)[full], window, max_val=1.0).mean()
    return (1 - share) * l1 + share * (1 - s)


def loss_terms(rendered: dict[str, Tensor], batch: RayBatch, weights: LossWeights, truncation: float,
               keep: Tensor | None = None) -> dict[str, Tensor]:
    """The terms of one step: rgb, sem, depth, feat (absent without features), sdf, and total (their weighted
    sum). Depth terms use only rays with valid depth; semantics only labelled rays; colour and features only the
    rays of `keep` (R,) bool when it is given."""
    valid = batch.depth > 0
    terms = {"rgb": l1_ssim(rendered["rgb"], batch.rgb, batch.patch, weights.ssim_rgb, keep)}
    sem = l1_ssim(rendered["sem"], batch.probs, batch.patch, weights.ssim_sem, batch.labelled)
    if bool(batch.labelled.any()) and weights.ce_sem > 0:
        p = rendered["sem"][batch.labelled].gather(1, batch.labels[batch.labelled][:, None])[:, 0]
        sem = sem + weights.ce_sem * -(p.clamp_min(1e-6)).log().mean()
    terms["sem"] = sem
    terms["depth"] = (rendered["depth"] - batch.depth).abs()[valid].mean() if bool(valid.any()) else sem * 0.0
    if batch.features is not None and "feat" in rendered:
        gap = (rendered["feat"] - batch.features).abs().mean(dim=1)
        gap = gap if keep is None else gap[keep]
        terms["feat"] = gap.mean() if gap.numel() else rendered["feat"].sum() * 0.0
    terms["sdf"] = sdf_terms(rendered["t"], rendered["sdf"], batch.depth, truncation)
    total = (weights.rgb * terms["rgb"] + weights.sem * terms["sem"] + weights.depth * terms["depth"]
             + weights.sdf * terms["sdf"])
    if "feat" in terms:
        total = total + weights.feat * terms["feat"]
    terms["total"] = total
    return terms


def sdf_terms(t: Tensor, sdf: Tensor, depth: Tensor, truncation: float) -> Tensor:
    """SNI-SLAM's geometric supervision, in units of the truncation: samples in front of the observed depth by more
    than the truncation are pushed to sdf = truncation (free space), samples within it to depth - t (the signed
    distance along the ray). t, sdf (R,S) metres; depth (R,), rays without depth left out."""
    valid = depth > 0
    if not bool(valid.any()):
        return sdf.sum() * 0.0
    gap = depth[:, None] - t  # (R,S) metres in front of the observed surface
    target = gap.clamp(max=truncation)
    free = (gap > truncation) & valid[:, None]
    near = (gap.abs() <= truncation) & valid[:, None]
    err = ((sdf - target) / truncation) ** 2
    parts = [(err * mask).sum() / mask.sum() for mask in (free, near) if bool(mask.any())]  # masked means
    return sum(parts) / len(parts) if parts else sdf.sum() * 0.0
