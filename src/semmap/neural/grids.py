"""Multi-scale feature grids sampled by trilinear (dense) or bilinear-per-plane (tri-plane) interpolation."""

from __future__ import annotations

import contextlib
import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def normalise(points: Tensor, lo: Tensor, hi: Tensor) -> Tensor:
    """World points (N,3) -> grid coordinates in [-1,1] over the box [lo, hi] (outside: beyond +-1)."""
    return (points - lo) / (hi - lo) * 2.0 - 1.0


def sample_volume(volume: Tensor, x: Tensor) -> Tensor:
    """Trilinear lookup: volume (C,D,H,W) over (z,y,x) and x (N,3) in [-1,1] as (x,y,z) -> (N,C).

    The grid's corner vertices sit at -1 and +1 (align_corners), so a field stored at the vertices is
    reproduced exactly at them and linearly between; outside the box the border value is held."""
    grid = x.reshape(1, -1, 1, 1, 3).to(volume.dtype)
    out = F.grid_sample(volume[None], grid, mode="bilinear", padding_mode="border", align_corners=True)
    return out.reshape(volume.shape[0], -1).T


PLANE_KINDS = ("planes", "planes_product")  # how the three lookups combine: sum (ESLAM, SNI-SLAM) | product (K-Planes)


def combine_planes(lookups: Tensor, kind: str, dim: int) -> Tensor:
    """The three plane lookups along `dim` summed ('planes') or multiplied ('planes_product')."""
    return lookups.prod(dim=dim) if kind == "planes_product" else lookups.sum(dim=dim)


def sample_planes(planes: Tensor, x: Tensor, kind: str = "planes") -> Tensor:
    """Tri-plane lookup: planes (3,C,R,R) for the xy, xz and yz planes, x (N,3) in [-1,1] -> (N,C), the sum of
    the three bilinear lookups (ESLAM's and SNI-SLAM's rule) or, kind 'planes_product', their product (K-Planes':
    a feature is large only where all three planes agree, so a surface's trace on one plane does not reappear
    everywhere along the axis it is shared over)."""
    coords = plane_coordinates(x)  # (3,N,2)
    out = F.grid_sample(planes, coords[:, :, None, :].to(planes.dtype), mode="bilinear", padding_mode="border",
                        align_corners=True)  # (3,C,N,1)
    return combine_planes(out[..., 0], kind, 0).T


def plane_coordinates(x: Tensor) -> Tensor:
    """x (N,3) -> (3,N,2): its (x,y), (x,z) and (y,z) coordinates, one pair per plane."""
    return torch.stack([x[:, :2], x[:, 0::2], x[:, 1:]])


_REUSED: dict[tuple, tuple[list[Tensor], Tensor]] | None = None  # inside reused_stacks(): key -> (sources, stack)


@contextlib.contextmanager
def reused_stacks():
    """Within the block the planes must not change (tracking queries a frozen field ~10 times a frame): each
    concatenation of plane sets that needs no gradient (stacked_planes) is made once and reused, and dropped at the
    end. A version counter cannot tell when to drop it outside such a block: fused Adam steps the planes in place
    without bumping theirs. A nested block starts its own."""
    global _REUSED
    outer, _REUSED = _REUSED, {}
    try:
        yield
    finally:
        _REUSED = outer


def stacked_planes(plane_sets: list[Tensor]) -> Tensor:
    """The plane sets concatenated along the planes, (3n,C,R,R); inside reused_stacks() and without gradients,
    one concatenation per set of planes for the whole block (the default fine planes: 16 MB, 1-4 ms a copy here)."""
    if len(plane_sets) == 1:
        return plane_sets[0]
    if _REUSED is None or (torch.is_grad_enabled() and any(p.requires_grad for p in plane_sets)):
        return torch.cat(plane_sets)
    key = tuple((id(p), p.data_ptr()) for p in plane_sets)  # ids stay unique: the entry holds its sources
    if key not in _REUSED:
        _REUSED[key] = (list(plane_sets), torch.cat(plane_sets))
    return _REUSED[key][1]


def sample_plane_sets(plane_sets: list[Tensor], x: Tensor, kind: str = "planes") -> list[Tensor]:
    """Several tri-plane sets of one shape, each (3,C,R,R), at the same points x (N,3) in [-1,1] -> one (N,C) per
    set, as sample_planes gives it, from a single grid_sample over all their planes (its CPU backward shares out
    the work by plane: nine or six planes keep two threads busier than three)."""
    n = len(plane_sets)
    coords = plane_coordinates(x)[:, :, None, :]  # (3,N,1,2)
    planes = stacked_planes(plane_sets)
    out = F.grid_sample(planes, coords.repeat(n, 1, 1, 1).to(planes.dtype), mode="bilinear", padding_mode="border",
                        align_corners=True)  # (3n,C,N,1)
    combined = combine_planes(out[..., 0].reshape(n, 3, *out.shape[1:3]), kind, 1)  # (n,C,N)
    return [part.T for part in combined]


def grouped_lookup(grids: list["FeatureGrid"], points_w: Tensor) -> list[Tensor]:
    """Each grid's features at points_w (N,3) -> a list of (N,C) in the order of `grids`; tri-plane grids of one
    shape over one box are sampled together (sample_plane_sets), the rest one by one."""
    groups: dict[tuple, list[int]] = {}
    for i, grid in enumerate(grids):
        key = (grid.kind, tuple(grid.data.shape), tuple(grid.lo.tolist()), tuple(grid.hi.tolist()))
        groups.setdefault(key if grid.kind in PLANE_KINDS else (i,), []).append(i)
    out: list[Tensor | None] = [None] * len(grids)
    for members in groups.values():
        first = grids[members[0]]
        if first.kind not in PLANE_KINDS:
            out[members[0]] = first(points_w)
            continue
        x = normalise(points_w, first.lo, first.hi)
        for i, feature in zip(members, sample_plane_sets([grids[i].data for i in members], x, first.kind)):
            out[i] = feature
    return out


def cells(extent: float, resolution: float) -> int:
    """Vertices along a side of `extent` metres at `resolution` metres per cell (at least 2)."""
    return max(2, int(math.ceil(extent / resolution - 1e-6)) + 1)  # a side of exactly n cells has n + 1 vertices


class FeatureGrid(nn.Module):
    """One scale: a grid of `channels` features over the box [lo, hi] at `resolution` metres per cell.

    kind 'planes': three axis planes (memory grows with the square of the size), their lookups summed;
    'planes_product': the same planes multiplied (initialised near one, so the product starts near one); 'dense': a
    3D volume."""

    def __init__(self, lo: Tensor, hi: Tensor, resolution: float, channels: int, kind: str = "planes",
                 init_std: float = 0.01):
        super().__init__()
        if kind not in (*PLANE_KINDS, "dense"):
            raise ValueError(f"grid kind must be one of {', '.join((*PLANE_KINDS, 'dense'))}, got {kind!r}")
        self.kind, self.resolution = kind, float(resolution)
        self.register_buffer("lo", torch.as_tensor(lo, dtype=torch.float32).clone())
        self.register_buffer("hi", torch.as_tensor(hi, dtype=torch.float32).clone())
        extent = (torch.as_tensor(hi, dtype=torch.float64) - torch.as_tensor(lo, dtype=torch.float64)).tolist()
        nx, ny, nz = (cells(e, resolution) for e in extent)
        if kind == "dense":
            shape = (channels, nz, ny, nx)
        else:  # square planes of the largest side, so the three fit one tensor
            r = max(nx, ny, nz)
            shape = (3, channels, r, r)
        self.data = nn.Parameter(torch.randn(shape) * init_std + (1.0 if kind == "planes_product" else 0.0))

    def forward(self, points_w: Tensor) -> Tensor:
        """points_w (N,3) world metres -> (N,C)."""
        x = normalise(points_w, self.lo, self.hi)
        return sample_volume(self.data, x) if self.kind == "dense" else sample_planes(self.data, x, self.kind)


def scale_kinds(kind: str | list[str], scales: int) -> list[str]:
    """One grid kind per scale: a single kind for every scale, or a list with one per scale (e.g. [dense, planes]:
    a coarse volume beside fine planes)."""
    kinds = [kind] * scales if isinstance(kind, str) else list(kind)
    if len(kinds) != scales:
        raise ValueError(f"{len(kinds)} grid kinds ({', '.join(kinds)}) for {scales} scales: give one kind per scale")
    return kinds


class MultiScaleGrid(nn.Module):
    """K scales of one feature type; forward gives (N,K,C): the scales as K tokens of C channels. kind: one kind
    for every scale or one per scale (scale_kinds)."""

    def __init__(self, lo: Tensor, hi: Tensor, resolutions: list[float], channels: int,
                 kind: str | list[str] = "planes"):
        super().__init__()
        kinds = scale_kinds(kind, len(resolutions))
        self.scales = nn.ModuleList(FeatureGrid(lo, hi, r, channels, k) for r, k in zip(resolutions, kinds))
        self.channels = int(channels)

    def forward(self, points_w: Tensor) -> Tensor:
        return torch.stack([grid(points_w) for grid in self.scales], dim=1)
