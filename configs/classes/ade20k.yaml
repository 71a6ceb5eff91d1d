# The 150 classes of the ADE20K scene-parsing benchmark (ids 1..150, 0 = other, ignored): data=ade20k
name: ade20k
path: null
num_classes: 151
