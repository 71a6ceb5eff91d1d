# ScanNet's 20 benchmark classes (ids 1..20, 0 = unlabelled): the default; maps, the tuner and Sem-SLAM use these
name: scannet20
path: null
num_classes: 21
