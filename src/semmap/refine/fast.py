"""The fast dense CRF: pydensecrf's mean-field model in PyTorch (CPU or GPU) on a permutohedral lattice."""

from __future__ import annotations

from collections import OrderedDict

import torch
from torch import Tensor

from semmap.errors import ConfigError
from semmap.refine.checks import CRFParameters, check_inputs
from semmap.refine.kernels import (DenseKernel, FinalMessages, Messages, bilateral_features, dense_kernel,
                                   spatial_features, subset_kernel)
from semmap.refine.lattice_kernels import compiled_threads, weighted_normalise, weighted_normalise_rows

UNARY_CLIP = 1e-5  # probabilities are clipped here before -log, as pydensecrf.utils.unary_from_softmax
_SAFE_EXP = 60.0  # while every energy is below this, plain exp(E) is safe for every pixel (see normalise_exp)


def coarse_points(height: int, width: int, step: int, device=None) -> Tensor:
    """(n,) int64 row-major indices of the pixels on every step-th row and column, from (0, 0)."""
    ys = torch.arange(0, height, step, device=device)
    xs = torch.arange(0, width, step, device=device)
    return (ys[:, None] * width + xs[None]).reshape(-1)


def safe_exp(messages: Tensor) -> Tensor:
    """exp(messages - s) in place for messages (N,C): s = 0 while every value is <= 60, else each row's largest
    (a common factor per pixel, which its normalisation removes)."""
    if float(messages.max()) <= _SAFE_EXP:
        return messages.exp_()
    return messages.sub_(messages.amax(1, keepdim=True)).exp_()


def product_normalise(probs: Tensor, messages: Tensor, compiled: bool | None = None) -> Tensor:
    """softmax(log clip(probs) + messages) over classes as clip(probs) * exp(messages - s), normalised.

    probs (C,N) and messages (N,C), consumed -> (C,N). s = 0 while every message is <= 60 (messages are >= 0 and
    clipped probs >= 1e-5, so nothing over- or underflows), else each pixel's largest message. compiled: the
    compiled loop (default on the CPU) or tensor operations (any device).
    """
    messages = safe_exp(messages)
    if (probs.device.type == "cpu") if compiled is None else compiled:
        return torch.from_numpy(weighted_normalise(probs.numpy(), messages.numpy(), UNARY_CLIP))
    out = probs.clamp(UNARY_CLIP, 1.0).mul_(messages.t())
    return out.div_(out.sum(0, keepdim=True))


def normalise_exp(energy: Tensor) -> Tensor:
    """Softmax over classes of energy (N,C), in place: exp(E - s) / sum exp(E - s), s as in safe_exp.

    Each pixel's best energy is >= log(1/C) (its unary part, the log of clipped probabilities summing to at
    least one, has a term >= log(1/C); messages are >= 0), so while every energy is <= 60 plain exp(E) neither
    overflows nor underflows (s = 0). Otherwise s is the per-pixel maximum, as in pydensecrf's expAndNormalize.
    """
    energy = safe_exp(energy)
    total = energy @ torch.ones(energy.shape[1], 1, dtype=energy.dtype, device=energy.device)
    return energy.div_(total)


def mean_field(probs: Tensor, kernels: list[tuple[DenseKernel, float]], iterations: int,
               messages: Messages | None = None, compiled: bool | None = None) -> Tensor:
    """Q = softmax(-U), then I times Q = softmax(-U + sum_k w_k K~_k Q), with U = -log(probs) (N,C) -> Q (N,C).

    This is pydensecrf's DenseCRF::inference with Potts compatibilities: kernel k's message is w_k K~_k Q
    (its filter includes the pixel itself), and each iteration updates all pixels at once. probs are clipped to
    [1e-5, 1] first, as pydensecrf.utils.unary_from_softmax does (so Q0 = the clipped probs, renormalised).
    messages: the kernels' Messages when already built. compiled: each update as clip(p) * exp(m), normalised,
    in a compiled loop (default on the CPU), or as softmax(log p + m) in tensor operations (any device).
    """
    clipped = probs.clamp(UNARY_CLIP, 1.0)
    q = clipped / (clipped @ torch.ones(clipped.shape[1], 1, dtype=clipped.dtype, device=clipped.device))
    if not kernels or not iterations:
        return q
    messages = messages or Messages(kernels)
    if (clipped.device.type == "cpu") if compiled is None else compiled:  # p * exp(m), see product_normalise
        for _ in range(iterations):
            q = safe_exp(messages(q))
            weighted_normalise_rows(clipped.numpy(), q.numpy())
        return q
    log_probs = clipped.log_()
    for _ in range(iterations):
        q = normalise_exp(messages(q).add_(log_probs))
    return q


class FastDenseCRF(CRFParameters):
    """Callable refine(probs (C,H,W), rgb (H,W,3) uint8) -> refined probs (C,H,W) float32, same device as probs.

    Gaussian kernel exp(-|p_i-p_j|^2 / 2 gaussian_sxy^2) and bilateral kernel exp(-|p_i-p_j|^2 / 2 bilateral_sxy^2
    - |I_i-I_j|^2 / 2 bilateral_srgb^2), Potts weights *_compat. iterations = 0 returns probs unchanged.
    device: where the work runs ('cpu', 'cuda', 'cuda:1', or 'auto' = cuda when available).
    threads: torch's CPU threads while refining (restored after; the compiled loops use as many); None = torch's
    setting. On a machine busy with other work, 1 avoids threads waiting on each other at every step.
    downsample: f > 1 runs iterations 1..I-1 on every f-th pixel of every f-th row, with each kernel as wide in
    image pixels as before, and the last iteration on every pixel, its messages sliced from the coarse q at the
    pixel's own position and colour (about 4x less work at f = 2; 99.6% of labels as pydensecrf's on real VGA
    frames). 1 runs every iteration on every pixel, as pydensecrf does.
    The spatial kernel depends only on the image size, so it is built once per size and kept.
    """

    def __init__(self, iterations: int = 5, gaussian_sxy: float = 3.0, gaussian_compat: float = 3.0,
                 bilateral_sxy: float = 80.0, bilateral_srgb: float = 13.0, bilateral_compat: float = 10.0,
                 device: str = "cpu", threads: int | None = None, downsample: int = 2):
        super().__init__(iterations, gaussian_sxy, gaussian_compat, bilateral_sxy, bilateral_srgb, bilateral_compat)
        if isinstance(downsample, bool) or downsample not in (1, 2, 3, 4):
            raise ConfigError(f"crf.downsample must be 1, 2, 3 or 4 (1 = every iteration on every pixel), got "
                              f"{downsample}")
        self.downsample = int(downsample)
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        if threads is not None and (int(threads) != threads or threads < 1):
            raise ConfigError(f"crf.threads must be a whole number >= 1 or null, got {threads}")
        self.threads = None if threads is None else int(threads)
        self._spatial: OrderedDict[tuple, DenseKernel] = OrderedDict()

    def _repr_fields(self) -> list[str]:
        return super()._repr_fields() + [f"device='{self.device}'", f"threads={self.threads}",
                                         f"downsample={self.downsample}"]

    def spatial_kernel(self, height: int, width: int, step: int = 1) -> DenseKernel:
        """The Gaussian kernel of a grid of pixels `step` apart (built on first use, the last 4 grids kept)."""
        key = (height, width, step)
        if key not in self._spatial:
            self._spatial[key] = dense_kernel(spatial_features(height, width, self.gaussian_sxy / step,
                                                               self.device))
            while len(self._spatial) > 4:
                self._spatial.popitem(last=False)
        self._spatial.move_to_end(key)
        return self._spatial[key]

    def __call__(self, probs: Tensor, rgb) -> Tensor:
        if self.threads is None or self.threads == torch.get_num_threads():
            return self._refine(probs, rgb)
        saved = torch.get_num_threads()
        torch.set_num_threads(self.threads)
        try:
            return self._refine(probs, rgb)
        finally:
            torch.set_num_threads(saved)

    def _refine(self, probs: Tensor, rgb) -> Tensor:
        with compiled_threads(torch.get_num_threads()):
            return self._refine_checked(*check_inputs(probs, rgb))

    def _refine_checked(self, probs: Tensor, rgb: Tensor) -> Tensor:
        C, H, W = probs.shape
        if self.iterations == 0:
            return probs
        if self.downsample > 1 and (self.gaussian_compat > 0 or self.bilateral_compat > 0):
            return self._refine_coarse(probs.to(self.device), rgb).to(probs.device)
        kernels = []
        if self.gaussian_compat > 0:
            kernels.append((self.spatial_kernel(H, W), self.gaussian_compat))
        if self.bilateral_compat > 0:
            features = bilateral_features(rgb.to(self.device), self.bilateral_sxy, self.bilateral_srgb)
            kernels.append((dense_kernel(features, row=W), self.bilateral_compat))
        q = mean_field(probs.to(self.device).reshape(C, -1).t().contiguous(), kernels, self.iterations)
        return q.t().reshape(C, H, W).to(probs.device)

    def _refine_coarse(self, probs: Tensor, rgb: Tensor) -> Tensor:
        """Iterations 1..I-1 on every f-th pixel of every f-th row (f = downsample), the last on all pixels: each
        pixel's final message comes from the coarse q, sliced at its own colour and position. probs are on the
        CRF's device already."""
        C, H, W = probs.shape
        f = self.downsample
        h, w = -(-H // f), -(-W // f)
        coarse = probs[:, ::f, ::f].reshape(C, -1).t().contiguous()  # (n,C)
        kernels, bilateral = [], None
        if self.gaussian_compat > 0:
            kernels.append((self.spatial_kernel(h, w, f), self.gaussian_compat))
        if self.bilateral_compat > 0:
            features = bilateral_features(rgb.to(self.device), self.bilateral_sxy, self.bilateral_srgb)
            bilateral = subset_kernel(features, coarse_points(H, W, f, self.device), row=W)
            kernels.append((bilateral.kernel, self.bilateral_compat))
        messages = Messages(kernels)
        q = mean_field(coarse, kernels, self.iterations - 1, messages)  # (n,C)
        final = FinalMessages(messages, (H, W), f, bilateral, self.bilateral_compat,
                              kernels[0][0] if self.gaussian_compat > 0 else None, self.gaussian_compat)
        return product_normalise(probs.reshape(C, -1), final(q)).reshape(C, H, W)
