"""Segmenters: RGB-D MobileNet v1, MobileNetV2-PSPNet, PSPNet-50; checkpoints and full-resolution inference."""

from semmap.models.builders import mobilenet_rgbd, pspnet_mobilenet_v2, pspnet_resnet50
from semmap.models.checkpoint import load_segmenter, save_segmenter
from semmap.models.inference import predict_labels, predict_logits
from semmap.models.segmenter import Segmenter

__all__ = ["Segmenter", "load_segmenter", "mobilenet_rgbd", "predict_labels", "predict_logits", "pspnet_mobilenet_v2",
           "pspnet_resnet50", "save_segmenter"]
