"""The field's surface: SDF on a regular grid, marching cubes (scikit-image), class-coloured vertices, PLY."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from semmap.classes import PALETTE
from semmap.neural.field import SemanticField
from semmap.utils.io import atomic_path
from semmap.utils.probabilities import predicted_labels


@torch.no_grad()
def query(field: SemanticField, points_w: Tensor, chunk: int = 65536) -> dict[str, Tensor]:
    """The field at many points (N,3), in chunks, without gradients: sdf (N,), rgb (N,3), sem logits (N,C)."""
    outs = [field(points_w[s:s + chunk]) for s in range(0, points_w.shape[0], chunk)]
    return {k: torch.cat([o[k] for o in outs]) for k in ("sdf", "rgb", "sem")}


def grid_points(lo: Tensor, hi: Tensor, resolution: float) -> tuple[Tensor, tuple[int, int, int]]:
    """Vertices of a regular grid over [lo, hi] every `resolution` metres: (X*Y*Z,3) in x-major order, (X,Y,Z)."""
    axes = [torch.arange(float(a), float(b) + 1e-6, resolution) for a, b in zip(lo.tolist(), hi.tolist())]
    x, y, z = torch.meshgrid(*axes, indexing="ij")
    return torch.stack([x, y, z], dim=-1).reshape(-1, 3), tuple(len(a) for a in axes)


def extract_mesh(field: SemanticField, resolution: float = 0.05) -> dict[str, np.ndarray]:
    """Marching cubes on the field's SDF: vertices (V,3) world metres, faces (F,3), labels (V,) (1..C-1),
    colours (V,3) in [0,1], probs (V,C). Empty arrays when the field holds no zero crossing."""
    from skimage.measure import marching_cubes

    points, shape = grid_points(field.lo.cpu(), field.hi.cpu(), resolution)
    sdf = query(field, points.to(field.lo.device))["sdf"].cpu().reshape(shape).numpy()
    if not (sdf.min() < 0 < sdf.max()):
        return {"vertices": np.zeros((0, 3), np.float32), "faces": np.zeros((0, 3), np.int64),
                "labels": np.zeros(0, np.int64), "colours": np.zeros((0, 3), np.float32),
                "probs": np.zeros((0, field.num_classes), np.float32)}
    verts, faces, _, _ = marching_cubes(sdf, level=0.0, spacing=(resolution,) * 3)
    verts_w = torch.as_tensor(verts.copy(), dtype=torch.float32) + field.lo.cpu()
    at = query(field, verts_w.to(field.lo.device))
    probs = torch.softmax(at["sem"], dim=1).cpu()
    return {"vertices": verts_w.numpy(), "faces": faces.astype(np.int64),
            "labels": predicted_labels(probs, dim=1).numpy(), "colours": at["rgb"].cpu().numpy(),
            "probs": probs.numpy()}


def write_mesh_ply(path: str | Path, mesh: dict[str, np.ndarray], palette: np.ndarray = PALETTE) -> Path:
    """Binary PLY: vertices with class colours (red green blue), label and the field's colour (rgb_*); faces."""
    from plyfile import PlyData, PlyElement

    n = len(mesh["vertices"])
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
              ("label", "u1"), ("rgb_red", "u1"), ("rgb_green", "u1"), ("rgb_blue", "u1")]
    vertex = np.empty(n, dtype=fields)
    for i, axis in enumerate("xyz"):
        vertex[axis] = mesh["vertices"][:, i]
    cls = palette[mesh["labels"]]
    vertex["red"], vertex["green"], vertex["blue"] = cls[:, 0], cls[:, 1], cls[:, 2]
    vertex["label"] = mesh["labels"].astype(np.uint8)
    rgb = np.clip(mesh["colours"] * 255 + 0.5, 0, 255).astype(np.uint8)
    vertex["rgb_red"], vertex["rgb_green"], vertex["rgb_blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    face = np.empty(len(mesh["faces"]), dtype=[("vertex_indices", "i4", (3,))])
    face["vertex_indices"] = mesh["faces"]
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(vertex, "vertex"), PlyElement.describe(face, "face")], text=False).write(str(tmp))
    return Path(path)
