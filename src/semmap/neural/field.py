"""The Sem-SLAM field: multi-scale grids -> attention fusion -> decoders, and its rendering along rays."""

from __future__ import annotations

import logging
import math
import os
import shutil

import torch
from torch import Tensor, nn

from semmap.neural.decoders import Decoders, sdf_density
from semmap.neural.fusion import Fusion, ShapeFeatures
from semmap.neural.grids import MultiScaleGrid, grouped_lookup, normalise
from semmap.neural.render import composite, render_weights


def cpp_compiler() -> str | None:
    """The C++ compiler torch.compile's CPU backend would use (CXX, g++, clang++ or c++ on PATH), or None."""
    found = (shutil.which(name) for name in (os.environ.get("CXX") or "g++", "clang++", "c++"))
    return next((path for path in found if path), None)


class SemanticField(nn.Module):
    """A neural semantic field over the box [lo, hi] (world metres).

    geometry grids at `geo_resolutions`, appearance and semantic grids at `app_resolutions` (K scales each, the
    same K), `channels` per grid; forward(points_w (N,3)) -> sdf (N,) metres, rgb (N,3), sem logits (N,C),
    feat (N,F) when feature_dim > 0. geo_grid: the geometry grids' own kind (None: `grid`), e.g. planes_product
    for the geometry alone, or one kind per scale, e.g. [dense, planes] (a coarse volume beside fine planes). The
    decoders give the signed distance in units of the truncation; the density rule reads it in `sdf_unit` metres,
    with learnable sharpness alpha_geo and alpha_sem.
    """

    def __init__(self, lo, hi, num_classes: int, *, feature_dim: int = 0, geo_resolutions=(0.24, 0.06),
                 app_resolutions=(0.24, 0.03), channels: int = 16, grid: str = "planes", fusion: str = "cross_self",
                 hidden: int = 32, truncation: float = 0.06, sdf_unit: float = 0.01, alpha_geo: float = 1.0,
                 alpha_sem: float = 1.0, geo_grid: str | list[str] | None = None):
        super().__init__()
        if len(geo_resolutions) != len(app_resolutions):
            raise ValueError("geometry and appearance grids need the same number of scales (the attention tokens)")
        lo, hi = torch.as_tensor(lo, dtype=torch.float32), torch.as_tensor(hi, dtype=torch.float32)
        self.spec = {"lo": lo.tolist(), "hi": hi.tolist(), "num_classes": int(num_classes),
                     "feature_dim": int(feature_dim), "geo_resolutions": [float(r) for r in geo_resolutions],
                     "app_resolutions": [float(r) for r in app_resolutions], "channels": int(channels),
                     "grid": grid, "fusion": fusion, "hidden": int(hidden), "truncation": float(truncation),
                     "sdf_unit": float(sdf_unit), "alpha_geo": float(alpha_geo), "alpha_sem": float(alpha_sem),
                     "geo_grid": geo_grid if geo_grid is None or isinstance(geo_grid, str) else list(geo_grid)}
        self.register_buffer("lo", lo.clone())
        self.register_buffer("hi", hi.clone())
        K = len(geo_resolutions)
        self.num_classes, self.feature_dim = int(num_classes), int(feature_dim)
        self.truncation, self.sdf_unit = float(truncation), float(sdf_unit)
        self.geo = MultiScaleGrid(lo, hi, geo_resolutions, channels, geo_grid or grid)
        self.rgb = MultiScaleGrid(lo, hi, app_resolutions, channels, grid)
        self.sem = MultiScaleGrid(lo, hi, app_resolutions, channels, grid)
        self.shape = ShapeFeatures(K, channels)
        self.fusion = Fusion(K, channels, fusion)
        self.decoders = Decoders(self.fusion.width, num_classes, feature_dim, hidden)
        self.log_alpha_geo = nn.Parameter(torch.tensor(math.log(alpha_geo)))
        self.log_alpha_sem = nn.Parameter(torch.tensor(math.log(alpha_sem)))
        self.networks: tuple[nn.Module, nn.Module, nn.Module] = (self.shape, self.fusion, self.decoders)  # as called

    def compile_networks(self) -> "SemanticField":
        """torch.compile the shape MLP, the fusion and the decoders (mapper.compile): inductor fuses their many small
        elementwise operations. The grid lookups stay eager (inductor's grid_sample is slower than ATen's). The
        parameters and the state_dict are the same; the first calls of each kind (training, no_grad, new sizes)
        compile, tens of seconds on a cold cache (reused from inductor's disk cache afterwards)."""
        if cpp_compiler() is None:
            raise RuntimeError("compiling the field's networks needs a C++ compiler (g++ or clang++) on PATH, or CXX")
        logging.getLogger("torch.utils.cpp_extension").setLevel(logging.ERROR)  # "no CUDA runtime": true, and no matter
        self.networks = tuple(torch.compile(part) for part in (self.shape, self.fusion, self.decoders))
        return self

    @property
    def compiled(self) -> bool:
        """Whether compile_networks ran (the networks are called through torch.compile)."""
        return self.networks[1] is not self.fusion

    @property
    def alpha_geo(self) -> Tensor:
        return self.log_alpha_geo.exp()

    @property
    def alpha_sem(self) -> Tensor:
        return self.log_alpha_sem.exp()

    def grid_tokens(self, points_w: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The geometry, appearance and semantic tokens at points_w (N,3), each (N,K,C): what self.geo, self.rgb
        and self.sem give, with grids of one shape sampled in one call."""
        types = (self.geo, self.rgb, self.sem)
        grids = [grid for t in types for grid in t.scales]
        features = grouped_lookup(grids, points_w)
        K = len(self.geo.scales)
        return tuple(torch.stack(features[j * K:(j + 1) * K], dim=1) for j in range(len(types)))

    def forward(self, points_w: Tensor, sem_trains_shared: bool = True) -> dict[str, Tensor]:
        """sem_trains_shared False: a loss on the semantic logits trains only h_sem, the semantic part of the fused
        feature g (and what h_sem is made from), not the appearance, geometry and shape parts the head also reads."""
        shape, fusion, decoders = self.networks
        geo, rgb, sem = self.grid_tokens(points_w)
        g = fusion(geo, rgb, sem, shape(normalise(points_w, self.lo, self.hi)))
        out = decoders(g, 0 if sem_trains_shared else self.fusion.sem_width)
        out["sdf"] = out["sdf"] * self.truncation
        return out

    def densities(self, sdf_m: Tensor, sem_sdf_m: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Geometric and semantic densities of signed distances in metres (any shape); the semantic one of
        sem_sdf_m where given (the same distances detached, say)."""
        sem_sdf_m = sdf_m if sem_sdf_m is None else sem_sdf_m
        geometric = sdf_density(sdf_m / self.sdf_unit, self.alpha_geo)
        return geometric, sdf_density(sem_sdf_m / self.sdf_unit, self.alpha_sem)

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        """'grids' (the feature planes or volumes) and 'networks' (everything else), for their own rates."""
        grids = [p for name, p in self.named_parameters() if name.split(".")[0] in ("geo", "rgb", "sem")]
        ids = {id(p) for p in grids}
        return {"grids": grids, "networks": [p for p in self.parameters() if id(p) not in ids]}


def render_rays(field: SemanticField, origins: Tensor, dirs: Tensor, t: Tensor,
                sem_moves_surface: bool = True, sem_trains_shared: bool = True) -> dict[str, Tensor]:
    """Render rays (R,3), (R,3) at sorted sample depths t (R,S) -> rgb (R,3), depth (R,) (as the paper: the
    weighted sum of sample depths), sem (R,C) rendered class probabilities, feat (R,F), opacity (R,) the sum of
    the geometric weights, opacity_sem (R,), and per sample sdf (R,S) metres and t. sem_moves_surface False
    renders the semantics with weights of the detached signed distance: a loss on them then reaches the signed
    distance only through the features the heads share, not through the semantic density. sem_trains_shared False
    keeps it from those shared features too, but for h_sem (SemanticField.forward)."""
    R, S = t.shape
    points = (origins[:, None, :] + t[..., None] * dirs[:, None, :]).reshape(-1, 3)
    # fields that know only forward(points) (as test fields do) render as before unless the option is asked for
    out = field(points) if sem_trains_shared else field(points, sem_trains_shared=False)
    sdf = out["sdf"].reshape(R, S)
    sigma_geo, sigma_sem = field.densities(sdf, sdf if sem_moves_surface else sdf.detach())
    w_geo, w_sem = render_weights(sigma_geo), render_weights(sigma_sem)
    result = {"rgb": composite(w_geo, out["rgb"].reshape(R, S, 3)), "depth": composite(w_geo, t),
              "sem": composite(w_sem, torch.softmax(out["sem"], dim=-1).reshape(R, S, -1)),
              "opacity": w_geo.sum(dim=1), "opacity_sem": w_sem.sum(dim=1), "sdf": sdf, "t": t}
    if "feat" in out:
        result["feat"] = composite(w_geo, out["feat"].reshape(R, S, -1))
    return result
