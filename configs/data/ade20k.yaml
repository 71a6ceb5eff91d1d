# ADE20K scene parsing, the ADEChallengeData2016 layout: images/{training,validation}/*.jpg,
# annotations/{training,validation}/*.png (150 classes, 0 = other). RGB only (frames carry zero depth):
# give classes=ade20k with it; train with model.in_channels=3 (experiment=pspnet_mbv2_ade20k sets both).
name: ade20k
root: ???
scenes: null          # training | validation; null = both
every_n: 1
image_size: null      # ADE20K images differ in size; evaluation runs each at its own
max_depth: 10.0       # unused (no depth), kept for the depth channel's normalisation
dataset:
  _target_: semmap.data.ade20k.ADE20KDataset
  root: ${data.root}
  scenes: ${data.scenes}
  every_n: ${data.every_n}
  image_size: ${data.image_size}
