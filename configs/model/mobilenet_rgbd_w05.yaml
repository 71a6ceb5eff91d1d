# RGB-D MobileNet v1, width multiplier 0.5 (orb-slam-cnn paper, section 3.2)
_target_: semmap.models.builders.mobilenet_rgbd
width_mult: 0.5
in_channels: 4
num_classes: ${num_classes}
backbone_weights: null   # a local .pt/.pth state dict of the backbone; null = random initialisation
