"""The decoders N_sem, N_rgb, N_geo (and N_feat) on the fused feature g, and the paper's SDF-to-density rule."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def mlp(width_in: int, hidden: int, width_out: int, layers: int = 2) -> nn.Sequential:
    """`layers` hidden layers of `hidden` units with ReLU, then a linear output."""
    parts, width = [], width_in
    for _ in range(layers):
        parts += [nn.Linear(width, hidden), nn.ReLU()]
        width = hidden
    return nn.Sequential(*parts, nn.Linear(width, width_out))


def sdf_density(sdf: Tensor, alpha: Tensor) -> Tensor:
    """sigma = (1/alpha) * Sigmoid(-d/alpha) (the paper, after StyleSDF), d the signed distance (in the field's
    SDF unit), alpha > 0 the learnable sharpness; same shape as sdf."""
    return torch.sigmoid(-sdf / alpha) / alpha


class Decoders(nn.Module):
    """g (N,G) -> sdf (N,) in SDF units, rgb (N,3) in [0,1], semantic logits (N,C), features (N,F) (F=0: none)."""

    def __init__(self, width_in: int, num_classes: int, feature_dim: int = 0, hidden: int = 32):
        super().__init__()
        self.geo = mlp(width_in, hidden, 1)
        self.rgb = mlp(width_in, hidden, 3)
        self.sem = mlp(width_in, hidden, num_classes)
        self.feat = mlp(width_in, hidden, feature_dim) if feature_dim > 0 else None

    def heads(self) -> list[nn.Sequential]:
        return [self.geo, self.rgb, self.sem] + ([self.feat] if self.feat is not None else [])

    def forward(self, g: Tensor, sem_own: int = 0) -> dict[str, Tensor]:
        """sem_own > 0: the semantic head still reads all of g, but its gradient reaches g[:, :sem_own] alone (the
        semantic part of the fused feature); the rest of g takes none from it."""
        heads = self.heads()
        stacked = [h for h in heads if h is not self.sem] if sem_own else heads
        # the heads' first layers read the same g: one product of g with their stacked weights, (N, heads*hidden)
        first = torch.relu(torch.addmm(torch.cat([h[0].bias for h in stacked]), g,
                                       torch.cat([h[0].weight for h in stacked]).T))
        parts = list(first.split(heads[0][0].out_features, dim=1))
        if sem_own:  # the semantic head's first layer apart, its product split at sem_own
            W, b = self.sem[0].weight, self.sem[0].bias
            own = torch.addmm(b, g[:, :sem_own], W[:, :sem_own].T)
            parts.insert(2, torch.relu(torch.addmm(own, g[:, sem_own:].detach(), W[:, sem_own:].T)))
        raw = [h[2:](part) for h, part in zip(heads, parts)]
        out = {"sdf": raw[0][:, 0], "rgb": torch.sigmoid(raw[1]), "sem": raw[2]}
        if self.feat is not None:
            out["feat"] = raw[3]
        return out
