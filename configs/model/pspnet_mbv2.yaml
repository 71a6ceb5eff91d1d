# MobileNetV2-PSPNet (mobilenetv2-pspnet paper, section II.B); in_channels 3 = RGB only
_target_: semmap.models.builders.pspnet_mobilenet_v2
in_channels: 4
num_classes: ${num_classes}
aux: false
head_channels: 256
backbone_weights: null   # torchvision mobilenet_v2 state dict file (features.* keys); 3-channel conv widened to RGB-D
