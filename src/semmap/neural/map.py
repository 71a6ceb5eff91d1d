"""The Sem-SLAM field as a map of the map protocol (semmap/mapping/protocol.py): map.methods=[...,semslam].

With a checkpoint of train.py experiment=semslam (map.semslam.ckpt_path=CKPT) the trained field is the map and
integrate only counts observations; without one, the map keeps the observations it is given and fits a field
to them (bounds from their depth and poses) the first time it is rendered, listed or exported.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.neural.batch import FieldView
from semmap.neural.bounds import bounds_from_views
from semmap.neural.checkpoint import load_field
from semmap.neural.field import SemanticField
from semmap.neural.losses import LossWeights
from semmap.classes import PALETTE
from semmap.neural.mesh import extract_mesh, write_mesh_ply
from semmap.neural.optimise import Sampling, fit_views, make_optimizer, render_view
from semmap.neural.rays import resized_intrinsics
from semmap.observation import Observation
from semmap.types import MapElements, Rendering
from semmap.utils.io import atomic_path
from semmap.utils.probabilities import predicted_labels

log = logging.getLogger(__name__)


def view_of(obs: Observation) -> FieldView:
    """An observation as a training view of the field (depth where the observation's pixels are valid)."""
    f = obs.frame
    depth = torch.where(obs.valid, f.depth[0], torch.zeros_like(f.depth[0]))
    return FieldView(f.rgb, depth, obs.probs, obs.labelled, f.intrinsics.K, f.T_wc, obs.features, f.label,
                     f"{f.scene}/{f.frame_id}")


class NeuralFieldMap:
    """A neural semantic field behind the map protocol; `min_opacity`: rendered pixels less opaque show nothing."""

    palette = PALETTE  # (K,3) uint8 class colours of its mesh (task=maps sets the data's class set's)

    def __init__(self, ckpt_path: str | None = None, iterations: int = 300, patches: int = 16, patch_size: int = 8,
                 grid_lr: float = 0.01, network_lr: float = 0.001, mesh_resolution: float = 0.05,
                 element_resolution: float = 0.05, min_opacity: float = 0.5, sampling: Sampling | None = None,
                 weights: LossWeights | None = None, field_kwargs: dict | None = None, seed: int = 0,
                 num_classes: int = 21, render_scale: float = 0.25, device: str = "cpu"):
        self.device = torch.device(device)
        self.field: SemanticField | None = None
        if ckpt_path:
            self.field, _ = load_field(ckpt_path, self.device)
        self.ckpt_path = ckpt_path
        self.iterations, self.patches, self.patch_size = int(iterations), int(patches), int(patch_size)
        self.grid_lr, self.network_lr = float(grid_lr), float(network_lr)
        self.mesh_resolution, self.element_resolution = float(mesh_resolution), float(element_resolution)
        self.min_opacity, self.render_scale = float(min_opacity), float(render_scale)
        self.sampling = sampling or Sampling()
        self.weights = weights or LossWeights()
        self.field_kwargs, self.seed, self.num_classes = dict(field_kwargs or {}), int(seed), int(num_classes)
        self.views: list[FieldView] = []
        self.observed = 0

    def integrate(self, obs: Observation) -> None:
        self.observed += 1
        if self.ckpt_path is None:
            self.views.append(view_of(obs))

    def _fitted(self) -> SemanticField:
        """The field, fitted to the kept observations first if there is no trained one."""
        if self.field is not None:
            return self.field
        if not self.views:
            raise ValueError("the Sem-SLAM map has no observations to fit")
        lo, hi = bounds_from_views([v.depth for v in self.views], [v.K for v in self.views],
                                   [v.T_wc for v in self.views])
        feature_dim = 0 if self.views[0].features is None else int(self.views[0].features.shape[0])
        field = SemanticField(lo, hi, self.num_classes, feature_dim=feature_dim, **self.field_kwargs).to(self.device)
        optimizer = make_optimizer(field, self.grid_lr, self.network_lr)
        generator = torch.Generator().manual_seed(self.seed)
        with torch.enable_grad():
            terms = fit_views(field, self.views, self.iterations, optimizer, self.sampling, self.weights,
                              self.patches, self.patch_size, generator)
        log.info("fitted the Sem-SLAM field to %d views in %d iterations: %s", len(self.views), self.iterations,
                 ", ".join(f"{k} {v:.4f}" for k, v in terms.items()))
        self.field = field.eval()
        self.views = []
        return self.field

    def render(self, K: Tensor, T_wc: Tensor, height: int, width: int, probabilities: bool = True) -> Rendering:
        """Rendered at render_scale of the camera's size (rays are costly on the CPU), then brought up to it:
        labels and depth by nearest pixel, probabilities bilinearly."""
        h, w = max(1, round(height * self.render_scale)), max(1, round(width * self.render_scale))
        r = render_view(self._fitted(), resized_intrinsics(K, height, width, h, w), T_wc, h, w, self.sampling)
        shown = r["hit"] & (r["opacity"] >= self.min_opacity)
        labels = torch.where(shown, predicted_labels(r["probs"], dim=0), torch.zeros_like(shown, dtype=torch.int64))
        depth = torch.where(shown, r["depth"], torch.full_like(r["depth"], float("inf")))
        up = lambda x, mode: F.interpolate(x[None].float(), size=(height, width), mode=mode)[0]  # noqa: E731
        labels = up(labels[None], "nearest")[0].long()
        depth = up(depth[None], "nearest")[0]
        probs = up(r["probs"], "bilinear") if probabilities else None
        return Rendering(labels.cpu(), None if probs is None else probs.cpu(), depth.cpu())

    def elements(self) -> MapElements:
        """Points of the surface: the vertices of the field's mesh at element_resolution, with their classes."""
        mesh = extract_mesh(self._fitted(), self.element_resolution)
        positions = torch.as_tensor(mesh["vertices"], dtype=torch.float32)
        probs = torch.as_tensor(mesh["probs"], dtype=torch.float32)
        return MapElements(positions, torch.as_tensor(mesh["labels"], dtype=torch.int64), probs.max(dim=1).values,
                           torch.as_tensor(mesh["colours"], dtype=torch.float32), 0.0, probs, dense=True)

    def nbytes(self) -> int:
        field = self._fitted()
        return sum(t.numel() * t.element_size() for t in [*field.parameters(), *field.buffers()])

    def statistics(self) -> dict:
        field = self._fitted()
        return {"params": sum(p.numel() for p in field.parameters()), "observations": self.observed}

    def export(self, folder: Path, name: str) -> list[Path]:
        """name.pt (the field's spec and weights, torch.load with weights_only) and name.ply (its class mesh)."""
        field = self._fitted()
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        weights = folder / f"{name}.pt"
        with atomic_path(weights) as tmp:
            torch.save({"semmap_field": {"spec": dict(field.spec)},
                        "state_dict": {f"field.{k}": v.cpu() for k, v in field.state_dict().items()}}, tmp)
        mesh = write_mesh_ply(folder / f"{name}.ply", extract_mesh(field, self.mesh_resolution), self.palette)
        return [weights, mesh]
