"""The fast dense CRF: pydensecrf's mean-field model in PyTorch (CPU or GPU) on a permutohedral lattice."""

from __future__ import annotations

from collections import OrderedDict

import torch
from torch import Tensor

from semmap.errors import ConfigError
from semmap.refine.checks import CRFParameters, check_inputs
from semmap.refine.kernels import DenseKernel, Messages, bilateral_features, dense_kernel, spatial_features

UNARY_CLIP = 1e-5  # probabilities are clipped here before -log, as pydensecrf.utils.unary_from_softmax
_SAFE_EXP = 60.0  # while every energy is below this, plain exp(E) is safe for every pixel (see normalise_exp)


def normalise_exp(energy: Tensor) -> Tensor:
    """Softmax over classes of energy (N,C), in place: exp(E - s) / sum exp(E - s).

    Each pixel's best energy is >= log(1/C) (its unary part, the log of clipped probabilities summing to at
    least one, has a term >= log(1/C); messages are >= 0), so while every energy is <= 60 plain exp(E) neither
    overflows nor underflows (s = 0). Otherwise s is the per-pixel maximum, as in pydensecrf's expAndNormalize.
    """
    if float(energy.max()) <= _SAFE_EXP:
        energy.exp_()
    else:
        energy.sub_(energy.amax(1, keepdim=True)).exp_()
    total = energy @ torch.ones(energy.shape[1], 1, dtype=energy.dtype, device=energy.device)
    return energy.div_(total)


def mean_field(probs: Tensor, kernels: list[tuple[DenseKernel, float]], iterations: int) -> Tensor:
    """Q = softmax(-U), then I times Q = softmax(-U + sum_k w_k K~_k Q), with U = -log(probs) (N,C) -> Q (N,C).

    This is pydensecrf's DenseCRF::inference with Potts compatibilities: kernel k's message is w_k K~_k Q
    (its filter includes the pixel itself), and each iteration updates all pixels at once. probs are clipped to
    [1e-5, 1] first, as pydensecrf.utils.unary_from_softmax does (so Q0 = the clipped probs, renormalised).
    """
    clipped = probs.clamp(UNARY_CLIP, 1.0)
    q = clipped / (clipped @ torch.ones(clipped.shape[1], 1, dtype=clipped.dtype, device=clipped.device))
    if not kernels or not iterations:
        return q
    log_probs = clipped.log_()
    messages = Messages(kernels)
    for _ in range(iterations):
        q = normalise_exp(messages(q).add_(log_probs))
    return q


class FastDenseCRF(CRFParameters):
    """Callable refine(probs (C,H,W), rgb (H,W,3) uint8) -> refined probs (C,H,W) float32, same device as probs.

    Gaussian kernel exp(-|p_i-p_j|^2 / 2 gaussian_sxy^2) and bilateral kernel exp(-|p_i-p_j|^2 / 2 bilateral_sxy^2
    - |I_i-I_j|^2 / 2 bilateral_srgb^2), Potts weights *_compat. iterations = 0 returns probs unchanged.
    device: where the work runs ('cpu', 'cuda', 'cuda:1', or 'auto' = cuda when available).
    threads: torch's CPU threads while refining (restored after); None = torch's setting. On a machine busy with
    other work, 1 avoids threads waiting on each other at every step.
    The spatial kernel depends only on the image size, so it is built once per size and kept.
    """

    def __init__(self, iterations: int = 5, gaussian_sxy: float = 3.0, gaussian_compat: float = 3.0,
                 bilateral_sxy: float = 80.0, bilateral_srgb: float = 13.0, bilateral_compat: float = 10.0,
                 device: str = "cpu", threads: int | None = None):
        super().__init__(iterations, gaussian_sxy, gaussian_compat, bilateral_sxy, bilateral_srgb, bilateral_compat)
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        if threads is not None and (int(threads) != threads or threads < 1):
            raise ConfigError(f"crf.threads must be a whole number >= 1 or null, got {threads}")
        self.threads = None if threads is None else int(threads)
        self._spatial: OrderedDict[tuple, DenseKernel] = OrderedDict()

    def _repr_fields(self) -> list[str]:
        return super()._repr_fields() + [f"device='{self.device}'", f"threads={self.threads}"]

    def spatial_kernel(self, height: int, width: int) -> DenseKernel:
        """The Gaussian kernel of an image size (built on first use, the last 4 sizes kept)."""
        key = (height, width)
        if key not in self._spatial:
            self._spatial[key] = dense_kernel(spatial_features(height, width, self.gaussian_sxy, self.device))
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
        probs, rgb = check_inputs(probs, rgb)
        C, H, W = probs.shape
        if self.iterations == 0:
            return probs
        kernels = []
        if self.gaussian_compat > 0:
            kernels.append((self.spatial_kernel(H, W), self.gaussian_compat))
        if self.bilateral_compat > 0:
            features = bilateral_features(rgb.to(self.device), self.bilateral_sxy, self.bilateral_srgb)
            kernels.append((dense_kernel(features), self.bilateral_compat))
        q = mean_field(probs.to(self.device).reshape(C, -1).t().contiguous(), kernels, self.iterations)
        return q.t().reshape(C, H, W).to(probs.device)
