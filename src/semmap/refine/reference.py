"""The reference dense CRF: Krähenbühl and Koltun's C++ implementation through pydensecrf (CPU only)."""

from __future__ import annotations

import numpy as np
import pydensecrf.densecrf as dcrf
import torch
from pydensecrf.utils import unary_from_softmax
from torch import Tensor

from semmap.refine.checks import CRFParameters, check_inputs
from semmap.refine.fast import UNARY_CLIP


class PyDenseCRF(CRFParameters):
    """Callable refine(probs (C,H,W), rgb (H,W,3) uint8) -> refined probs (C,H,W) float32, via pydensecrf.

    Unary -log(clip(probs, 1e-5)); addPairwiseGaussian(gaussian_sxy, gaussian_compat) and
    addPairwiseBilateral(bilateral_sxy, bilateral_srgb, rgb, bilateral_compat), both with the default
    DIAG_KERNEL / NORMALIZE_SYMMETRIC; inference(iterations). iterations = 0 returns probs unchanged.
    """

    def __call__(self, probs: Tensor, rgb) -> Tensor:
        probs, rgb = check_inputs(probs, rgb)
        C, H, W = probs.shape
        if self.iterations == 0:
            return probs
        crf = dcrf.DenseCRF2D(W, H, C)
        crf.setUnaryEnergy(np.ascontiguousarray(unary_from_softmax(probs.cpu().numpy(), clip=UNARY_CLIP)))
        if self.gaussian_compat > 0:
            crf.addPairwiseGaussian(sxy=self.gaussian_sxy, compat=self.gaussian_compat)
        if self.bilateral_compat > 0:
            crf.addPairwiseBilateral(sxy=self.bilateral_sxy, srgb=self.bilateral_srgb,
                                     rgbim=np.ascontiguousarray(rgb.cpu().numpy()), compat=self.bilateral_compat)
        q = np.asarray(crf.inference(self.iterations), dtype=np.float32).reshape(C, H, W)
        return torch.from_numpy(q).to(probs.device)
