# PSPNet-50: dilated ResNet-50 + the same pyramid pooling head (the reference row of the PSPNet paper's table)
_target_: semmap.models.builders.pspnet_resnet50
in_channels: 4
num_classes: ${num_classes}
aux: true
head_channels: 512
backbone_weights: null   # torchvision resnet50 state dict file; 3-channel conv1 widened to RGB-D
