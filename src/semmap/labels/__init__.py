"""Label sources for maps and the neural mapper: source(frame) -> LabelPrediction on the frame's prediction grid.

ground_truth: the ground truth (gt) and corrupted ground truth (gt_noisy); files: precomputed predictions;
segmenter: a trained network, optionally CRF-refined, and the one inference loop the segmentation tasks share.
"""

from semmap.labels.files import FileLabels
from semmap.labels.ground_truth import GroundTruthLabels, NoisyGroundTruthLabels
from semmap.labels.segmenter import Segmentation, SegmenterLabels, segment, segment_frame

__all__ = ["FileLabels", "GroundTruthLabels", "NoisyGroundTruthLabels", "Segmentation", "SegmenterLabels", "segment",
           "segment_frame"]
