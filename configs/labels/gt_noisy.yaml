# labels=gt_noisy labels.noise=gaussian|salt_pepper labels.level=0.1: ground truth corrupted as in the
# Sem-SLAM paper's noise ablation (gaussian: N(0, level^2) on each one-hot probability, clipped, renormalised;
# salt_pepper: a fraction `level` of the pixels gets a random class)
name: gt_noisy
noise: gaussian
level: 0.1
seed: ${seed}
source:
  _target_: semmap.labels.ground_truth.NoisyGroundTruthLabels
  noise: ${labels.noise}
  level: ${labels.level}
  seed: ${labels.seed}
  num_classes: ${classes.num_classes}
