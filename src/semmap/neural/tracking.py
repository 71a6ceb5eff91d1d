"""Camera tracking against a frozen field: a small se(3) update of a pose guess, fitted to the frame's pixels."""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, replace

import torch
from kornia.geometry.liegroup import Se3
from torch import Tensor

from semmap.geometry.se3 import invert, rotation_angle
from semmap.neural.batch import FieldView, RayBatch, in_world, sample_patches
from semmap.neural.field import SemanticField
from semmap.neural.gauss_newton import prior_precision, se3_update, track_gauss_newton
from semmap.neural.grids import reused_stacks
from semmap.neural.losses import LossWeights
from semmap.neural.optimise import Sampling, step_losses
from semmap.neural.photometric import ReferenceFrame
from semmap.utils.probabilities import predicted_labels


MODES = ("surface", "render")
OPTIMIZERS = ("adam", "gauss_newton")
GUESSES = ("constant_velocity", "orb")
# The motion prior (metres, degrees) that an ORB guess needs: without it Gauss-Newton moves the good guess to a wrong
# minimum where the map is thin (scene0001_00: 9.9 cm ATE without, 0.6 cm with)
ORB_PRIOR = (0.01, 0.5)
# The weight of the last frame's colour term that the Gauss-Newton tracker takes when none is given (the 60-frame
# synthetic room, six seeds, constant velocity, labels=gt: mean ATE 2.64 cm without it, 1.64 with 10, 1.50 with 30
# and no loss-growth rule; with 100 the salt-and-pepper seeds' mean was 1.58 and their worst 2.12 against 1.83)
FRAME_RGB = 30.0


@dataclass(frozen=True)
class TrackingSettings:
    """`iterations` of Adam on the pose update (rates decayed to a tenth along a cosine), mode 'render': the
    rendering losses on `patches` patches of `patch_size` pixels with `stratified` + `surface` samples per ray
    (SNI-SLAM: 8 iterations on 2000 pixels, lr 0.002 translation and 0.001 rotation); mode 'surface': the same
    colour, depth and semantic terms at `pixels` observed surface points (the pixel's depth back-projected: its
    signed distance should be 0, its colour and class the pixel's), one field query per pixel instead of one per
    sample. The frame fails when the loss rises above `max_loss_ratio` times its value at the guess, or when the
    pose moves more than `max_translation` metres or `max_rotation_deg` degrees from the guess (the online loop
    also fails a frame whose loss exceeds `max_loss_growth` times the median of its recent frames; None: never). The
    loss weights are the mapping's times `rgb_scale`, `sem_scale` and `depth_scale`: the CPU-sized field's colour and
    class boundaries are blurred by a centimetre or two, and at mapping weights they pull the pose off the truth.
    Observed points outside the field's box are left out; a frame with fewer than `min_inside` of its points inside
    fails. The online loop's guess is the mean motion per frame over the last `velocity_window` good frames (1: the last
    step alone). optimizer 'gauss_newton' (mode surface only) minimises the same surface loss by damped Gauss-Newton
    steps (gauss_newton.py; `iterations` field queries, spatial gradients by central differences of
    `gradient_step` metres) instead of Adam, with a Gaussian motion prior of standard deviations `prior_translation`
    metres and `prior_rotation_deg` degrees around the guess (0: none; None: ORB_PRIOR with guess 'orb', else none).
    guess 'orb': the caller gives each frame's motion from an ORB front end (tasks/semslam_online.py), and the guess
    is the last pose moved by it (constant velocity where the front end has none); a frame over the loss-growth
    limit is then kept when its tracked pose lies within `agree_translation` metres and `agree_rotation_deg` degrees
    of that guess (0: never). frame_rgb (gauss_newton only): the weight of a colour term against the last good
    frame's own image (photometric.ReferenceFrame; 0: off; None: FRAME_RGB with gauss_newton, else 0). The defaults
    here are SNI-SLAM's where it gives one; configs/mapper/default.yaml holds ours for the CPU."""

    mode: str = "surface"
    optimizer: str = "adam"
    iterations: int = 8
    pixels: int = 2000
    patches: int = 4
    patch_size: int = 8
    lr_translation: float = 0.002
    lr_rotation: float = 0.001
    stratified: int = 8
    surface: int = 8
    velocity_window: int = 1
    min_inside: float = 0.25
    rgb_scale: float = 0.1
    sem_scale: float = 0.25
    depth_scale: float = 2.5
    max_loss_ratio: float = 1.05
    max_loss_growth: float | None = None
    max_translation: float = 0.1
    max_rotation_deg: float = 10.0
    gradient_step: float = 0.01
    prior_translation: float | None = 0.0
    prior_rotation_deg: float | None = 0.0
    frame_rgb: float | None = 0.0
    guess: str = "constant_velocity"
    agree_translation: float = 0.0
    agree_rotation_deg: float = 0.0

    def __post_init__(self):
        if self.guess not in GUESSES:
            raise ValueError(f"tracking guess must be one of {', '.join(GUESSES)}, got {self.guess!r}")
        if self.frame_rgb is None:
            object.__setattr__(self, "frame_rgb", FRAME_RGB if self.optimizer == "gauss_newton" else 0.0)
        if self.frame_rgb > 0 and self.optimizer != "gauss_newton":
            raise ValueError("tracking frame_rgb (the last frame's colour term) needs optimizer 'gauss_newton'")
        for name, orb_value in zip(("prior_translation", "prior_rotation_deg"), ORB_PRIOR):
            if getattr(self, name) is None:  # frozen: set as the constructor would
                object.__setattr__(self, name, orb_value if self.guess == "orb" else 0.0)


@dataclass
class TrackResult:
    """T_wc (4,4) float32 the tracked pose (the guess where the frame failed), failed and why, the check-batch
    loss at the guess and at the result, and how far the pose moved (metres, degrees)."""

    T_wc: Tensor
    failed: bool
    reason: str
    loss_guess: float
    loss_tracked: float
    moved_m: float
    moved_deg: float


def constant_velocity(T_prev2: Tensor | None, T_prev: Tensor, frames: int = 1, T_last: Tensor | None = None) -> Tensor:
    """The next pose if the camera keeps its mean motion per frame between T_prev2 and T_prev, `frames` frames
    apart (the se(3) logarithm of T_prev2^-1 T_prev divided by `frames`), applied to T_last (default T_prev).

    A mean over several frames is less noisy than the last step alone: a tracked pose 1 cm off makes a one-frame
    velocity 1 cm off and the next guess 2 cm off, a four-frame velocity a quarter of that."""
    last = T_prev if T_last is None else T_last
    if T_prev2 is None:
        return last.clone()
    with torch.no_grad():
        relative = invert(T_prev2.double()) @ T_prev.double()
        if frames == 1:
            step = relative
        else:
            step = Se3.exp(Se3.from_matrix(relative[None]).log() / frames).matrix()[0]
        return (last.double() @ step).to(last.dtype)


def pose_change(T_a: Tensor, T_b: Tensor) -> tuple[float, float]:
    """(metres, degrees) between two poses (4,4)."""
    E = invert(T_a.double()) @ T_b.double()
    return float(E[:3, 3].norm()), float(torch.rad2deg(rotation_angle(E[None, :3, :3]))[0])


@contextlib.contextmanager
def frozen(field: SemanticField):
    """The field's parameters take no gradient inside the block (tracking moves the pose only), and its plane sets
    are concatenated once for the block (grids.reused_stacks)."""
    flags = [p.requires_grad for p in field.parameters()]
    for p in field.parameters():
        p.requires_grad_(False)
    try:
        with reused_stacks():  # the planes are the same for every query in the block
            yield field
    finally:
        for p, flag in zip(field.parameters(), flags):
            p.requires_grad_(flag)


def camera_batch(view: FieldView, patches: int, size: int, generator: torch.Generator | None) -> RayBatch:
    """Patches of the view with rays in its camera frame (origins 0, directions with z = 1)."""
    return sample_patches([replace(view, T_wc=torch.eye(4))], patches, size, generator)


def posed(batch: RayBatch, T_wc: Tensor) -> RayBatch:
    """A camera-frame batch of one view with its rays moved to the world by T_wc (4,4) (differentiable in T_wc)."""
    return in_world(batch, T_wc[None])


@dataclass
class SurfacePoints:
    """Observed surface points of a view in its camera frame: points (N,3) metres, rgb (N,3), labels (N,) int64
    (arg-max over classes 1..C-1), labelled (N,) bool."""

    points: Tensor
    rgb: Tensor
    labels: Tensor
    labelled: Tensor


def surface_points(view: FieldView, count: int, generator: torch.Generator | None = None) -> SurfacePoints:
    """`count` random pixels with depth, back-projected into the camera frame."""
    v, u = torch.nonzero(view.depth > 0, as_tuple=True)
    if v.numel() == 0:
        raise ValueError(f"view {view.name} has no depth")
    pick = torch.randint(v.numel(), (min(count, v.numel()),), generator=generator)
    v, u = v[pick], u[pick]
    z = view.depth[v, u]
    K = view.K
    points = torch.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], dim=1)
    probs = view.probs[:, v, u].T
    labelled = view.labelled[v, u]
    labels = torch.where(labelled, predicted_labels(probs, dim=1), torch.zeros_like(v))
    return SurfacePoints(points.to(torch.float32), view.rgb[:, v, u].T, labels, labelled)


def inside_box(obs: SurfacePoints, T_wc: Tensor, lo: Tensor, hi: Tensor) -> SurfacePoints:
    """The observed points that lie in the box [lo, hi] when the camera is at T_wc (4,4): outside it the field
    holds its border values, which say nothing about where the surface is."""
    world = obs.points @ T_wc[:3, :3].T + T_wc[:3, 3]
    keep = ((world >= lo) & (world <= hi)).all(dim=1)
    return SurfacePoints(obs.points[keep], obs.rgb[keep], obs.labels[keep], obs.labelled[keep])


def surface_loss(field: SemanticField, obs: SurfacePoints, T_wc: Tensor, weights: LossWeights) -> Tensor:
    """depth: |sdf| of the observed points moved to the world (in truncations, capped at one: points in unmapped
    space, whose distance means nothing yet, pull no harder than a truncation); colour: L1 to the pixels' colour;
    semantics: cross-entropy of the labelled pixels' classes; weighted as the mapping losses."""
    out = field(obs.points @ T_wc[:3, :3].T + T_wc[:3, 3])
    total = weights.depth * (out["sdf"].abs() / field.truncation).clamp(max=1.0).mean()
    total = total + weights.rgb * (out["rgb"] - obs.rgb).abs().mean()
    if weights.sem > 0 and bool(obs.labelled.any()):
        logp = torch.log_softmax(out["sem"][obs.labelled], dim=1)
        total = total + weights.sem * -logp.gather(1, obs.labels[obs.labelled][:, None]).mean()
    return total


def adam_track(loss_at, T_guess: Tensor, settings: TrackingSettings) -> Tensor:
    """`settings.iterations` Adam steps on the se(3) update of T_guess (4,4) minimising loss_at(T) -> the pose."""
    rho = torch.zeros(3, requires_grad=True)
    phi = torch.zeros(3, requires_grad=True)
    adam = torch.optim.Adam([{"params": [rho], "lr": settings.lr_translation},
                             {"params": [phi], "lr": settings.lr_rotation}])
    steps = max(settings.iterations, 1)
    schedule = torch.optim.lr_scheduler.LambdaLR(adam, lambda k: 0.1 + 0.45 * (1 + math.cos(math.pi * k / steps)))
    for _ in range(settings.iterations):
        total = loss_at(se3_update(T_guess, rho, phi))
        if not bool(torch.isfinite(total)):
            raise FloatingPointError("the tracking loss became non-finite")
        adam.zero_grad(set_to_none=True)
        total.backward()
        adam.step()
        schedule.step()
    with torch.no_grad():
        return se3_update(T_guess, rho, phi)


def track_view(field: SemanticField, view: FieldView, T_guess: Tensor, settings: TrackingSettings,
               weights: LossWeights, sampling: Sampling, generator: torch.Generator | None = None,
               reference: ReferenceFrame | None = None) -> TrackResult:
    """Fit the pose of `view` (its own T_wc is not read) starting from T_guess (4,4), the field frozen; reference:
    the last tracked frame, whose colour optimizer gauss_newton also matches with weight settings.frame_rgb.

    Raises FloatingPointError when the loss is not finite (the caller names the frame)."""
    if settings.mode not in MODES:
        raise ValueError(f"tracking mode must be one of {', '.join(MODES)}, got {settings.mode!r}")
    if settings.optimizer not in OPTIMIZERS:
        raise ValueError(f"tracking optimizer must be one of {', '.join(OPTIMIZERS)}, got {settings.optimizer!r}")
    if settings.optimizer == "gauss_newton" and settings.mode != "surface":
        raise ValueError("tracking optimizer 'gauss_newton' needs tracking mode 'surface'")
    T_guess = T_guess.to(torch.float32)
    weights = replace(weights, rgb=weights.rgb * settings.rgb_scale, sem=weights.sem * settings.sem_scale,
                      depth=weights.depth * settings.depth_scale)
    if settings.mode == "surface":
        drawn = surface_points(view, settings.pixels, generator)
        obs = inside_box(drawn, T_guess, field.lo, field.hi)
        if obs.points.shape[0] < settings.min_inside * drawn.points.shape[0]:
            reason = (f"only {obs.points.shape[0]} of {drawn.points.shape[0]} observed points lie in the map's box "
                      "(mapper.bounds, mapper.online_margin)")
            return TrackResult(T_guess.clone(), True, reason, math.nan, math.nan, 0.0, 0.0)
        loss_at = lambda T: surface_loss(field, obs, T, weights)  # noqa: E731
        check_loss = lambda T: float(loss_at(T))  # noqa: E731
    else:
        samples = replace(sampling, stratified=settings.stratified, surface=settings.surface)
        check = camera_batch(view, settings.patches, settings.patch_size, generator)
        check_generator = torch.Generator().manual_seed(int(torch.randint(2 ** 31, (1,), generator=generator)))
        state = check_generator.get_state()

        def loss_at(T: Tensor) -> Tensor:
            batch = camera_batch(view, settings.patches, settings.patch_size, generator)
            return step_losses(field, posed(batch, T), samples, weights, generator)["total"]

        def check_loss(T: Tensor) -> float:
            check_generator.set_state(state)  # the same samples along the same pixels at the guess and the result
            return float(step_losses(field, posed(check, T), samples, weights, check_generator)["total"])

    with frozen(field):
        with torch.no_grad():
            loss_guess = check_loss(T_guess)
        if not math.isfinite(loss_guess):
            raise FloatingPointError("the tracking loss at the pose guess is not finite")
        if settings.optimizer == "gauss_newton":
            T, _ = track_gauss_newton(field, obs, T_guess, weights, settings.iterations, settings.gradient_step,
                                      precision=prior_precision(settings.prior_translation, settings.prior_rotation_deg),
                                      reference=reference,
                                      reference_weight=settings.frame_rgb)
        else:
            T = adam_track(loss_at, T_guess, settings)
        with torch.no_grad():
            loss_tracked = check_loss(T)
    moved_m, moved_deg = pose_change(T_guess, T)
    reason = ""
    if not math.isfinite(loss_tracked):
        raise FloatingPointError("the tracking loss at the tracked pose is not finite")
    if loss_tracked > settings.max_loss_ratio * loss_guess:
        reason = f"the loss did not drop ({loss_guess:.4f} -> {loss_tracked:.4f})"
    elif moved_m > settings.max_translation or moved_deg > settings.max_rotation_deg:
        reason = f"the pose jumped {100 * moved_m:.1f} cm / {moved_deg:.1f} deg from its guess"
    return TrackResult(T_guess if reason else T, bool(reason), reason, loss_guess, loss_tracked, moved_m, moved_deg)
