"""Ray casting of a Room (axis-aligned boxes inside a box-shaped room) to z-depth, surfaces and colour."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from semmap.data.synthetic.layout import PATTERN, RAW, Room
from semmap.geometry.projection import pixel_rays, project_points
from semmap.types import Intrinsics

NEAR = 0.05  # metres: surfaces closer than this to the camera are not hit


@dataclass
class SceneArrays:
    """A Room flattened for rendering: surfaces 0..M-1 are boxes, M, M+1, M+2 wall, floor, ceiling."""

    size: Tensor  # (3,)
    lo: Tensor  # (S,3) surface bounds (the room itself for wall/floor/ceiling)
    hi: Tensor  # (S,3)
    raw: Tensor  # (S,) raw label ids
    colour: Tensor  # (S,3)
    pattern: Tensor  # (S,)
    scale: Tensor  # (S,)
    contrast: Tensor  # (S,)
    seed: Tensor  # (S,) int64
    num_boxes: int

    @classmethod
    def from_room(cls, room: Room) -> "SceneArrays":
        size = torch.tensor(room.size, dtype=torch.float32)
        boxes = room.boxes
        lo = [b.lo for b in boxes] + [np.zeros(3)] * 3
        hi = [b.hi for b in boxes] + [room.size] * 3
        mats = [b.material for b in boxes] + [room.wall, room.floor, room.ceiling]
        raw = [b.raw_id for b in boxes] + [RAW["wall"], RAW["floor"], RAW["ceiling"]]
        return cls(
            size=size,
            lo=torch.tensor(np.array(lo), dtype=torch.float32),
            hi=torch.tensor(np.array(hi), dtype=torch.float32),
            raw=torch.tensor(raw, dtype=torch.int64),
            colour=torch.tensor([m.colour for m in mats], dtype=torch.float32),
            pattern=torch.tensor([PATTERN[m.pattern] for m in mats], dtype=torch.int64),
            scale=torch.tensor([m.scale for m in mats], dtype=torch.float32),
            contrast=torch.tensor([m.contrast for m in mats], dtype=torch.float32),
            seed=torch.tensor([m.seed for m in mats], dtype=torch.int64),
            num_boxes=len(boxes),
        )


def camera_rays(K: Intrinsics, R_wc: Tensor) -> Tensor:
    """World-frame ray directions (H,W,3) scaled so that t along them is the camera z-depth."""
    xy = pixel_rays(K.K, K.height, K.width, dtype=torch.float32)
    d_c = torch.cat([xy, torch.ones_like(xy[..., :1])], dim=-1)
    return d_c @ R_wc.T


def cast(scene: SceneArrays, K: Intrinsics, T_wc: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """First hits along each pixel ray: z-depth (H,W), surface index (H,W), face axis (H,W), rays (H,W,3).

    Each box is tested only on the pixels inside its projected bounding rectangle.
    """
    T_wc = T_wc.to(torch.float32)
    R, o = T_wc[:3, :3], T_wc[:3, 3]
    d = camera_rays(K, R)
    d_safe = torch.where(d.abs() < 1e-9, torch.full_like(d, 1e-9), d)
    inv = 1.0 / d_safe
    # leaving the room: the nearest positive slab exit
    t_axes = torch.where(d_safe > 0, (scene.size - o) * inv, (0.0 - o) * inv)
    best_t, best_axis = t_axes.min(dim=-1)
    M = scene.num_boxes
    # wall (axis 0 or 1) -> M, floor (z, looking down) -> M+1, ceiling -> M+2
    best_surface = torch.where(best_axis < 2, M, torch.where(d_safe[..., 2] < 0, M + 1, M + 2))
    corners_sel = torch.tensor([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=torch.float32)
    H, W, K_matrix = K.height, K.width, K.K
    for m in range(M):
        lo, hi = scene.lo[m], scene.hi[m]
        corners = lo + corners_sel * (hi - lo)
        c_cam = (corners - o) @ R  # (8,3) camera frame
        z = c_cam[:, 2]
        if bool((z <= NEAR).all()):
            continue
        if bool((z > NEAR).all()):
            uv, _ = project_points(c_cam, K_matrix)
            u, v = uv[:, 0], uv[:, 1]
            u0, u1 = max(int(u.min().floor()), 0), min(int(u.max().ceil()) + 1, W)
            v0, v1 = max(int(v.min().floor()), 0), min(int(v.max().ceil()) + 1, H)
            if u0 >= u1 or v0 >= v1:
                continue
        else:
            u0, u1, v0, v1 = 0, W, 0, H
        inv_r = inv[v0:v1, u0:u1]
        t1 = (lo - o) * inv_r
        t2 = (hi - o) * inv_r
        t_near, axis = torch.minimum(t1, t2).max(dim=-1)
        t_far = torch.maximum(t1, t2).min(dim=-1).values
        window_t = best_t[v0:v1, u0:u1]
        hit = (t_near <= t_far) & (t_near > NEAR) & (t_near < window_t)
        best_t[v0:v1, u0:u1] = torch.where(hit, t_near, window_t)
        best_axis[v0:v1, u0:u1] = torch.where(hit, axis, best_axis[v0:v1, u0:u1])
        best_surface[v0:v1, u0:u1] = torch.where(hit, m, best_surface[v0:v1, u0:u1])
    return best_t, best_surface, best_axis, d


# --- procedural textures (functions of surface coordinates in metres, so they stay put across views) ---
_P1, _P2, _P3 = 73856093, 19349663, 83492791


def hash01(i: Tensor, j: Tensor, seed: Tensor) -> Tensor:
    """Deterministic pseudo-random numbers in [0,1) from integer lattice coordinates and a seed."""
    h = (i * _P1) ^ (j * _P2) ^ (seed * _P3)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).to(torch.float32) / float(0x1000000)


def value_noise(s: Tensor, t: Tensor, period: Tensor | float, seed: Tensor) -> Tensor:
    """Smooth lattice noise in [0,1] with the given period (metres)."""
    x, y = s / period, t / period
    xi, yi = torch.floor(x), torch.floor(y)
    fx, fy = x - xi, y - yi
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    xi, yi = xi.to(torch.int64), yi.to(torch.int64)
    a, b = hash01(xi, yi, seed), hash01(xi + 1, yi, seed)
    c, d = hash01(xi, yi + 1, seed), hash01(xi + 1, yi + 1, seed)
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def fbm(s, t, period, seed) -> Tensor:
    """Three octaves of value noise, finest first weighted most (texture for features)."""
    return (0.5 * value_noise(s, t, period, seed) + 0.3 * value_noise(s, t, period * 3.1, seed + 1)
            + 0.2 * value_noise(s, t, period * 9.7, seed + 2))


def _frac(x: Tensor) -> Tensor:
    return x - torch.floor(x)


def albedo(pattern: Tensor, base: Tensor, scale: Tensor, contrast: Tensor, seed: Tensor, s: Tensor, t: Tensor,
           us: Tensor, ut: Tensor) -> Tensor:
    """Surface colour (N,3) from the pattern id (N,), base colour (N,3), world (s,t) and local (us,ut) in [0,1]."""
    out = base.clone()
    for name, pid in PATTERN.items():
        m = pattern == pid
        if not bool(m.any()):
            continue
        b, sc, co, se = base[m], scale[m], contrast[m], seed[m]
        ss, tt, uu, vv = s[m], t[m], us[m], ut[m]
        out[m] = _PATTERNS[name](b, sc, co, se, ss, tt, uu, vv).clamp(0, 1)
    return out


def _noise(b, sc, co, se, s, t, u, v):
    n = fbm(s, t, 0.035 * sc, se)
    return b * (1 + co * 1.4 * (n - 0.5))[:, None]


def _planks(b, sc, co, se, s, t, u, v):
    width, length = 0.14 * sc, 1.1 * sc
    row = torch.floor(s / width).to(torch.int64)
    offset = hash01(row, row * 0 + 7, se) * length
    col = torch.floor((t + offset) / length).to(torch.int64)
    tint = 0.72 + 0.56 * hash01(row, col, se)
    grain = value_noise(s * 8.0, t * 0.5, 0.1 * sc, se + 3)
    gap = ((_frac(s / width) < 0.04) | (_frac((t + offset) / length) < 0.012)).float()
    shade = tint * (0.85 + co * 0.5 * (grain - 0.5)) * (1 - 0.55 * gap)
    return b * shade[:, None]


def _tiles(b, sc, co, se, s, t, u, v):
    size = 0.3 * sc
    i, j = torch.floor(s / size).to(torch.int64), torch.floor(t / size).to(torch.int64)
    tint = 0.82 + 0.36 * co * hash01(i, j, se)
    grout = ((_frac(s / size) < 0.04) | (_frac(t / size) < 0.04)).float()
    fine = fbm(s, t, 0.02, se + 5)
    return b * (tint * (0.9 + 0.2 * fine) * (1 - 0.45 * grout))[:, None]


def _wallpaper(b, sc, co, se, s, t, u, v):
    # irregular splotches: one per lattice cell at a random offset, size and shade, so nothing repeats
    spacing = 0.12 * sc
    ci, cj = torch.floor(s / spacing).to(torch.int64), torch.floor(t / spacing).to(torch.int64)
    ds = _frac(s / spacing) - (0.25 + 0.5 * hash01(ci, cj, se + 21))
    dt = _frac(t / spacing) - (0.25 + 0.5 * hash01(ci, cj, se + 22))
    radius = 0.06 + 0.16 * hash01(ci, cj, se + 23)
    present = hash01(ci, cj, se + 24) < 0.7
    dot = (((ds * ds + dt * dt) < radius * radius) & present).float()
    strength = 0.15 + 0.35 * hash01(ci, cj, se + 25)
    n = fbm(s, t, 0.06 * sc, se)
    shade = (0.9 + co * 0.6 * (n - 0.5)) * (1 - strength * dot)
    return b * shade[:, None]


def _fabric(b, sc, co, se, s, t, u, v):
    n = fbm(s, t, 0.02 * sc, se)
    stripe_w = 0.05 + 0.1 * hash01(se * 0, se * 0 + 1, se)
    stripes = (_frac((s + t * 0.3) / (stripe_w * sc)) < 0.5).float()
    shade = (0.8 + co * 0.6 * (n - 0.5)) * (1 - 0.25 * stripes)
    return b * shade[:, None]


def _glass(b, sc, co, se, s, t, u, v):
    frame = (u < 0.05) | (u > 0.95) | (v < 0.06) | (v > 0.94) | ((u - 0.5).abs() < 0.015) | ((v - 0.55).abs() < 0.015)
    sky = torch.stack([0.6 + 0.3 * v, 0.75 + 0.2 * v, 0.95 + 0.0 * v], dim=-1)
    clouds = fbm(s, t, 0.15, se)[:, None]
    trees = (v < 0.35 + 0.15 * value_noise(s, s * 0, 0.2, se + 9)).float()[:, None]
    green = torch.stack([0.2 + 0.2 * clouds[:, 0], 0.4 + 0.3 * clouds[:, 0], 0.15 + 0.1 * clouds[:, 0]], dim=-1)
    view = (sky * (0.85 + 0.3 * clouds)) * (1 - trees) + green * trees
    return torch.where(frame[:, None], torch.full_like(view, 0.92), view)


def _picture(b, sc, co, se, s, t, u, v):
    border = (u < 0.06) | (u > 0.94) | (v < 0.07) | (v > 0.93)
    r = value_noise(s, t, 0.09, se + 11)
    g = value_noise(s, t, 0.07, se + 12)
    bl = value_noise(s, t, 0.11, se + 13)
    art = torch.stack([r, g, bl], dim=-1)
    art = torch.floor(art * 4) / 3  # posterised: sharp colour edges
    return torch.where(border[:, None], torch.full_like(art, 0.12), 0.15 + 0.8 * art)


def _shelves(b, sc, co, se, s, t, u, v):
    shelf_h = 0.36
    level = torch.floor(t / shelf_h).to(torch.int64)
    in_shelf = _frac(t / shelf_h)
    board = in_shelf < 0.07
    book_w = 0.03 + 0.02 * hash01(torch.floor(s / 0.04).to(torch.int64), level, se)
    book = torch.floor(s / book_w).to(torch.int64)
    height = 0.55 + 0.35 * hash01(book, level, se + 1)
    colour = torch.stack([hash01(book, level, se + k) for k in (2, 3, 4)], dim=-1) * 0.8 + 0.1
    gap = in_shelf > height
    side = (u < 0.04) | (u > 0.96)
    out = torch.where(gap[:, None], torch.full_like(colour, 0.1), colour)
    return torch.where((board | side)[:, None], b, out)


def _panel(b, sc, co, se, s, t, u, v):
    n_u = 1 + (hash01(se * 0, se * 0, se) > 0.5).to(torch.int64)
    n_v = 1 + (hash01(se * 0 + 1, se * 0, se) * 3).to(torch.int64)
    pu, pv = _frac(u * n_u), _frac(v * n_v)
    groove = (pu < 0.04) | (pu > 0.96) | (pv < 0.04) | (pv > 0.96)
    handle = ((pu - 0.5).abs() < 0.08) & ((pv - 0.85).abs() < 0.025)
    n = fbm(s, t, 0.05, se)
    shade = (0.92 + co * 0.3 * (n - 0.5)) * (1 - 0.45 * groove.float()) * (1 - 0.7 * handle.float())
    return b * shade[:, None]


_PATTERNS = {"noise": _noise, "planks": _planks, "tiles": _tiles, "wallpaper": _wallpaper, "fabric": _fabric,
             "glass": _glass, "picture": _picture, "shelves": _shelves, "panel": _panel}

LIGHT_KEY = torch.tensor([0.35, 0.55, 0.75])
LIGHT_FILL = torch.tensor([-0.5, -0.3, 0.4])


def shade_hits(scene: SceneArrays, T_wc: Tensor, t: Tensor, surface: Tensor, axis: Tensor, rays: Tensor) -> Tensor:
    """Colour image (H,W,3) in [0,1] of the hits returned by `cast` from the camera at T_wc."""
    H, W = t.shape
    o = T_wc[:3, 3].to(torch.float32)
    t, surf, ax, d = t.reshape(-1), surface.reshape(-1), axis.reshape(-1), rays.reshape(-1, 3)
    p = o + t[:, None] * d
    # the two in-plane coordinates of the hit face: (y,z), (x,z) or (x,y)
    first = torch.where(ax == 0, 1, 0)
    second = torch.where(ax == 2, 1, 2)
    s_coord = p.gather(1, first[:, None])[:, 0]
    t_coord = p.gather(1, second[:, None])[:, 0]
    lo, hi = scene.lo[surf], scene.hi[surf]
    span = (hi - lo).clamp_min(1e-6)
    local = (p - lo) / span
    us = local.gather(1, first[:, None])[:, 0]
    ut = local.gather(1, second[:, None])[:, 0]
    # faces of different orientation get decorrelated textures
    seed = scene.seed[surf] + ax * 101
    colour = albedo(scene.pattern[surf], scene.colour[surf], scene.scale[surf], scene.contrast[surf], seed,
                    s_coord, t_coord, us, ut)
    normal = torch.zeros_like(p)
    normal.scatter_(1, ax[:, None], -torch.sign(d.gather(1, ax[:, None])))
    key = (normal @ (LIGHT_KEY / LIGHT_KEY.norm())).clamp_min(0)
    fill = (normal @ (LIGHT_FILL / LIGHT_FILL.norm())).clamp_min(0)
    lamp = torch.cat([scene.size[:2] / 2, scene.size[2:] - 0.3])
    to_lamp = lamp - p
    dist = to_lamp.norm(dim=-1).clamp_min(0.1)
    point = ((normal * to_lamp).sum(-1) / dist).clamp_min(0) / (1 + 0.12 * dist * dist)
    light = 0.38 + 0.3 * key + 0.12 * fill + 0.45 * point
    return (colour * light[:, None]).clamp(0, 1).reshape(H, W, 3)


def incidence_cos(axis: Tensor, rays: Tensor) -> Tensor:
    """|cos| of the angle between each ray and the normal of the face it hit (H,W)."""
    along = rays.gather(-1, axis[..., None])[..., 0].abs()
    return along / rays.norm(dim=-1)
