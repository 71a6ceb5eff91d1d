"""The paper's forward feature fusion (section 3.1): cross-attention across feature types, then self-attention.

Our reading of what the paper leaves open:
- tokens: each feature type at a sample point is a set of K tokens of C channels, one per grid scale, so
  attention runs over scales, separately at every sample (and is therefore permutation-equivariant over samples);
- shape features: a small MLP over the sample position (its Fourier features) gives K tokens of C channels;
- the normaliser ||f||_2^2 of the paper's cross-attention is the squared norm of each key token;
- self-attention scales by sqrt(d), d the channel width (the paper writes d);
- the paper's g = [h_sem; h_rgb; h_geo] has no place for the shape branch: its output O_SA(T_shape) is
  concatenated to the geometric part, as shape is geometric information. Appearance (rgb) features take part in
  no attention in the paper and enter g as their grid features.
fusion='concat' skips attention (g = grid features, shape included), 'cross' applies cross-attention only,
'cross_self' (the paper) cross- then self-attention.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

FUSIONS = ("concat", "cross", "cross_self")


def token_scores(query: Tensor, key: Tensor) -> Tensor:
    """query key^T per sample: (N,K,C), (N,K,C) -> (N,K,K) as batched products (K = 2 takes
    two_token_attention instead)."""
    return torch.bmm(query, key.transpose(1, 2))


def weighted_tokens(weights: Tensor, value: Tensor) -> Tensor:
    """weights value per sample: (N,K,K), (N,K,C) -> (N,K,C)."""
    return torch.bmm(weights, value)


def two_token_attention(query: Tensor, key_difference: Tensor, value: Tensor) -> Tensor:
    """softmax attention over K = 2 tokens in closed form: query (N,2,C), key_difference (N,C) the first key token
    less the second (already scaled), value (N,2,C) -> (N,2,C). A softmax of two scores is the sigmoid of their
    difference, so each output token is v_1 + sigmoid(q . (k_0 - k_1)) (v_0 - v_1): elementwise work instead of
    batched 2x2 products (the default field has K = 2 scales)."""
    first = torch.sigmoid((query * key_difference[:, None, :]).sum(-1, keepdim=True))  # (N,2,1)
    second_value = value[:, 1:2]
    return second_value + first * (value[:, 0:1] - second_value)


def cross_attention(query: Tensor, key: Tensor, value: Tensor, eps: float = 1e-6) -> Tensor:
    """softmax(query key^T / ||key||^2) value, per sample: (N,K,C) each -> (N,K,C).

    The paper's T_sem = softmax(f_geo f_shape^T / ||f_shape||^2) f_sem (key norms per key token)."""
    norms = (key * key).sum(-1).clamp_min(eps)  # (N,K)
    if key.shape[1] == 2:
        return two_token_attention(query, key[:, 0] / norms[:, 0:1] - key[:, 1] / norms[:, 1:2], value)
    return weighted_tokens(torch.softmax(token_scores(query, key) / norms[:, None, :], dim=-1), value)


class SelfAttention(nn.Module):
    """softmax(Q K^T / sqrt(d)) V with learned linear Q, K, V over the K tokens of each sample: (N,K,C) -> (N,K,C)."""

    def __init__(self, channels: int):
        super().__init__()
        self.q, self.k, self.v = (nn.Linear(channels, channels, bias=False) for _ in range(3))
        self.scale = 1.0 / math.sqrt(channels)

    def forward(self, x: Tensor) -> Tensor:
        if x.shape[1] == 2:
            return self.two_tokens(x)
        q, v = self.q(x), self.v(x)
        return weighted_tokens(torch.softmax(token_scores(q, self.k(x)) * self.scale, dim=-1), v)

    def two_tokens(self, x: Tensor) -> Tensor:
        """forward for K = 2, (N,2,C) -> (N,2,C), with three products of the width of one token instead of five: the
        keys enter only as their difference k_0 - k_1 = W_k d (d = x_0 - x_1); each score q_j . (k_0 - k_1) is
        x_j . (W_q^T W_k d) scaled; and v_1 + s_j (v_0 - v_1) = W_v (x_1 + s_j d), as the values are linear."""
        d = x[:, 0] - x[:, 1]  # (N,C)
        u = (self.k(d) * self.scale) @ self.q.weight  # (N,C): W_q^T (scaled k_0 - k_1)
        s = torch.sigmoid((x * u[:, None, :]).sum(-1, keepdim=True))  # (N,2,1): softmax weight of token 0
        return self.v(x[:, 1:2] + s * d[:, None, :])


class ShapeFeatures(nn.Module):
    """Shape tokens from the sample position: Fourier features of the normalised position through a small MLP,
    (N,3) in [-1,1] -> (N,K,C)."""

    def __init__(self, tokens: int, channels: int, frequencies: int = 6, hidden: int = 32):
        super().__init__()
        self.tokens, self.channels = tokens, channels
        self.register_buffer("bands", (2.0 ** torch.arange(frequencies)) * math.pi)
        self.mlp = nn.Sequential(nn.Linear(3 + 6 * frequencies, hidden), nn.ReLU(), nn.Linear(hidden, tokens * channels))

    def forward(self, x: Tensor) -> Tensor:
        angles = x[:, :, None] * self.bands  # (N,3,F)
        encoded = torch.cat([x, torch.sin(angles).flatten(1), torch.cos(angles).flatten(1)], dim=1)
        return self.mlp(encoded).reshape(-1, self.tokens, self.channels)


class Fusion(nn.Module):
    """(geo, rgb, sem, shape) tokens, each (N,K,C) -> g (N, 4*K*C) = [h_sem; h_rgb; h_geo; h_shape] (`width`);
    h_sem is g's first `sem_width` columns."""

    def __init__(self, tokens: int, channels: int, mode: str = "cross_self"):
        super().__init__()
        if mode not in FUSIONS:
            raise ValueError(f"fusion must be one of {', '.join(FUSIONS)}, got {mode!r}")
        self.mode = mode
        self.width = 4 * tokens * channels
        self.sem_width = tokens * channels
        if mode == "cross_self":
            self.sa_sem, self.sa_geo, self.sa_shape = (SelfAttention(channels) for _ in range(3))

    def forward(self, geo: Tensor, rgb: Tensor, sem: Tensor, shape: Tensor) -> Tensor:
        if self.mode != "concat":
            t_sem = cross_attention(geo, shape, sem)
            t_geo = cross_attention(sem, shape, geo)
            t_shape = cross_attention(geo, sem, shape)
            geo, sem, shape = t_geo, t_sem, t_shape
            if self.mode == "cross_self":
                geo, sem, shape = self.sa_geo(geo), self.sa_sem(sem), self.sa_shape(shape)
        return torch.cat([sem.flatten(1), rgb.flatten(1), geo.flatten(1), shape.flatten(1)], dim=1)
