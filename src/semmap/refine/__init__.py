"""Dense CRF refinement of segmenter output: pydensecrf (the reference) and a fast PyTorch backend.

Both are callables refine(probs (C,H,W), rgb (H,W,3) uint8) -> probs (C,H,W) built from numbers.
"""

from semmap.refine.fast import FastDenseCRF
from semmap.refine.reference import PyDenseCRF
from semmap.refine.upsample import labels, probabilities, upsample_logits

__all__ = ["FastDenseCRF", "PyDenseCRF", "labels", "probabilities", "upsample_logits"]
