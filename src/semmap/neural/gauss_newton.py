"""Levenberg-Marquardt tracking of a camera against a frozen field on observed surface points.

The cost is tracking.surface_loss's with its L1 terms made Huber (quadratic within a small delta): the points'
signed distance (in truncations, capped at one), their colour error and their classes' cross-entropy, each a
weighted mean. It is minimised by iteratively reweighted Gauss-Newton steps in the pose (the cross-entropy as the
square of sqrt(2 CE)), with the field's spatial gradients taken by central differences (one batched query of the
points and their six neighbours, no backward pass). Adam's steps have the size of its rate in every direction, so
in a direction the view hardly constrains (a camera facing a wall and the floor can slide along both) it follows
the noise; a Gauss-Newton step there is as small as the gradient, and an optional Gaussian motion prior around the
constant-velocity guess holds such directions at the guess.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from kornia.geometry.liegroup import Se3, So3
from torch import Tensor

from semmap.geometry.se3 import invert
from semmap.neural.photometric import ReferenceFrame

OFFSETS = torch.tensor([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                       dtype=torch.float32)  # the point, then its neighbours along +-x, +-y, +-z


@dataclass(frozen=True)
class Linearised:
    """The cost at a pose and its Gauss-Newton system: cost (float), H (6,6) and g (6,) float64 over the pose
    update [rho (metres), phi (rotation vector)] applied in the camera frame."""

    cost: float
    H: Tensor
    g: Tensor


def point_jacobians(points_c: Tensor, T_wc: Tensor) -> Tensor:
    """d(world point) / d(pose update) for camera-frame points (N,3) at T_wc (4,4), the update T exp(xi):
    (N,3,6) = R [I | -skew(p)]."""
    R = T_wc[:3, :3]
    eye = torch.eye(3, dtype=points_c.dtype).expand(points_c.shape[0], 3, 3)
    return R @ torch.cat([eye, -So3.hat(points_c)], dim=2)


def huber(r: Tensor, delta: float) -> Tensor:
    """|r| beyond delta, r^2 / (2 delta) + delta / 2 within it (L1 as delta -> 0); elementwise."""
    return F.smooth_l1_loss(r, torch.zeros_like(r), reduction="none", beta=delta) + delta / 2


@torch.no_grad()
def linearise(field, obs, T_wc: Tensor, weights, step: float, delta: float = 0.1,
              reference: ReferenceFrame | None = None, reference_weight: float = 0.0) -> Linearised:
    """The tracking cost at T_wc and its reweighted Gauss-Newton system. obs: SurfacePoints (camera frame); weights:
    LossWeights (already scaled for tracking); step: metres of the central differences. The cost is surface_loss's
    with its L1 terms made Huber within `delta` (truncations for the signed distance, colour units for colour): L1
    alone makes Gauss-Newton converge slowly; delta -> 0 gives surface_loss exactly. With a `reference` frame and
    a positive `reference_weight`, the Huber colour error to that frame's pixels where it sees the points (their
    mean) is added: the frame's sharp image where the field's colour is blurred."""
    points = obs.points
    N = points.shape[0]
    world = points @ T_wc[:3, :3].T + T_wc[:3, 3]
    queries = (world[:, None, :] + step * OFFSETS.to(world)[None]).reshape(-1, 3)  # (N*7,3)
    out = field(queries)
    J_point = point_jacobians(points, T_wc)  # (N,3,6)

    def split(values: Tensor) -> tuple[Tensor, Tensor]:
        """(N*7, m) -> values at the points (N,m) and their central-difference gradients (N,m,3)."""
        v = values.reshape(N, 7, -1)
        gradient = torch.stack([v[:, 1] - v[:, 2], v[:, 3] - v[:, 4], v[:, 5] - v[:, 6]], dim=-1) / (2 * step)
        return v[:, 0], gradient

    blocks: list[tuple[Tensor, Tensor, Tensor]] = []  # residuals (N,m), spatial gradients (N,m,3), IRLS weights (N,m)
    sdf, sdf_grad = split(out["sdf"][:, None] / field.truncation)
    inside = sdf.abs() < 1.0  # the capped term is flat beyond one truncation
    cost = weights.depth * huber(sdf, delta).clamp(max=1.0).mean()
    blocks.append((sdf, sdf_grad, weights.depth / N * inside / sdf.abs().clamp_min(delta)))
    rgb, rgb_grad = split(out["rgb"])
    error = rgb - obs.rgb
    cost = cost + weights.rgb * huber(error, delta).mean()
    blocks.append((error, rgb_grad, weights.rgb / (3 * N) / error.abs().clamp_min(delta)))
    labelled = obs.labelled
    if weights.sem > 0 and bool(labelled.any()):
        logp = torch.log_softmax(out["sem"].reshape(N, 7, -1), dim=-1)  # (N,7,C)
        nll = -logp.gather(2, obs.labels[:, None, None].expand(N, 7, 1))[..., 0]  # (N,7)
        ce, ce_grad = split(nll[..., None])
        count = int(labelled.sum())
        cost = cost + weights.sem * ce[labelled].sum() / count
        r = (2 * ce.clamp_min(0)).sqrt().clamp_min(1e-6)  # CE = r^2 / 2: a Gauss-Newton residual
        blocks.append((r, ce_grad / r[..., None], weights.sem / count * labelled[:, None].to(r)))
    if reference is not None and reference_weight > 0:
        colour, visible = reference.sample(queries)
        seen = visible.reshape(N, 7).all(dim=1)  # (N,): the point and its six neighbours
        count = int(seen.sum())
        if count > 0:
            values, gradient = split(colour)
            error = values - obs.rgb
            cost = cost + reference_weight * huber(error[seen], delta).mean()
            irls = reference_weight / (3 * count) / error.abs().clamp_min(delta) * seen[:, None].to(error)
            blocks.append((error, gradient, irls))
    H = torch.zeros(6, 6, dtype=torch.float64)
    g = torch.zeros(6, dtype=torch.float64)
    for r, spatial, w in blocks:
        J = (spatial @ J_point).double()  # (N,m,6)
        wd = w.double()
        H += torch.einsum("nm,nmi,nmj->ij", wd, J, J)
        g += torch.einsum("nm,nmi,nm->i", wd, J, r.double())
    return Linearised(float(cost), H, g)


def se3_update(T: Tensor, rho: Tensor, phi: Tensor) -> Tensor:
    """T (4,4) moved by exp([rho, phi]) in its own (camera) frame: T exp(xi); rho metres, phi a rotation vector."""
    return T @ Se3.exp(torch.cat([rho, phi])[None]).matrix()[0]


def solve(system: Linearised, damping: float) -> Tensor:
    """The damped step -(H + damping diag(H) + eps I)^-1 g, (6,) float64."""
    H = system.H
    scale = float(H.diagonal().max().clamp_min(1e-12))
    A = H + damping * torch.diag(H.diagonal()) + 1e-9 * scale * torch.eye(6, dtype=H.dtype)
    return -torch.linalg.solve(A, system.g)


@torch.no_grad()
def with_prior(system: Linearised, T_wc: Tensor, T_guess: Tensor, precision: Tensor) -> Linearised:
    """The system with the motion prior 0.5 xi^T P xi added, xi (6,) the se(3) logarithm of T_guess^-1 T_wc and
    P = diag(precision) (6,): the constant-velocity guess as a Gaussian on the pose, so a direction the view does
    not constrain keeps the guess instead of following noise."""
    xi = Se3.from_matrix((invert(T_guess.double()) @ T_wc.double())[None]).log()[0].double()
    P = precision.double()
    return Linearised(system.cost + 0.5 * float((P * xi * xi).sum()), system.H + torch.diag(P), system.g + P * xi)


def prior_precision(translation: float, rotation_deg: float) -> Tensor | None:
    """(6,) precisions of the motion prior: 1/sigma^2 for the translation (metres) and rotation (degrees) standard
    deviations; a sigma of 0 turns that part off, and None when both are."""
    if translation <= 0 and rotation_deg <= 0:
        return None
    t = 1.0 / translation ** 2 if translation > 0 else 0.0
    r = 1.0 / math.radians(rotation_deg) ** 2 if rotation_deg > 0 else 0.0
    return torch.tensor([t] * 3 + [r] * 3, dtype=torch.float64)


def limited(xi: Tensor, max_translation: float, max_rotation: float) -> Tensor:
    """xi (6,) scaled down, direction kept, so that its translation is at most max_translation metres and its
    rotation at most max_rotation radians (a trust region: a poorly fitted field's linearisation holds only nearby)."""
    scale = min(1.0, max_translation / max(float(xi[:3].norm()), 1e-12), max_rotation / max(float(xi[3:].norm()), 1e-12))
    return xi * scale


@torch.no_grad()  # kornia's Se3 holds its rotation as a Parameter: a pose built outside no_grad carries a graph
def track_gauss_newton(field, obs, T_guess: Tensor, weights, iterations: int, step: float = 0.01,
                       damping: float = 1e-3, precision: Tensor | None = None, max_translation: float = 0.02,
                       max_rotation_deg: float = 1.0, reference: ReferenceFrame | None = None,
                       reference_weight: float = 0.0) -> tuple[Tensor, int]:
    """Levenberg-Marquardt from T_guess (4,4): each iteration queries the field once at a candidate pose (the step
    limited to max_translation metres and max_rotation_deg degrees), keeps it when the cost (with the motion prior
    of `precision` (6,), see with_prior) fell and relaxes the damping, or raises the damping tenfold. reference,
    reference_weight: the last frame's colour term (see linearise).
    -> (pose (4,4), accepted steps)."""
    def system_at(T: Tensor) -> Linearised:
        system = linearise(field, obs, T, weights, step, reference=reference, reference_weight=reference_weight)
        return system if precision is None else with_prior(system, T, T_guess, precision)

    T = T_guess.clone()
    current = system_at(T)
    accepted = 0
    for _ in range(iterations):
        if not torch.isfinite(current.H).all() or not torch.isfinite(current.g).all():
            raise FloatingPointError("the tracking system is not finite")
        xi = limited(solve(current, damping), max_translation, math.radians(max_rotation_deg))
        candidate_T = se3_update(T.double(), xi[:3], xi[3:]).to(T.dtype)
        candidate = system_at(candidate_T)
        if candidate.cost < current.cost:
            T, current, accepted = candidate_T, candidate, accepted + 1
            damping = max(damping / 10, 1e-7)
        else:
            damping = min(damping * 10, 1e7)
    return T, accepted
