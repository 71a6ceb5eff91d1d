# NYUv2's 40 classes with their NYU ids (1..40, 0 = unlabelled); data=nyu classes=nyu40 reads them natively.
# A nyu40 checkpoint evaluates on scannet20 data through the NYU 40 -> 20 mapping.
name: nyu40
path: null
num_classes: 41
