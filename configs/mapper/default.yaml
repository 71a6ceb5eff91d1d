# The Sem-SLAM field (seeds/sem-slam-nerf-semantic-slam.txt, section 3). Where the paper gives no size we take
# SNI-SLAM's (CVPR 2024), marked "SNI-SLAM"; our own choices, mostly to fit the CPU, are marked "ours".
defaults:
  - weights: depth_prior   # mapper/weights=balanced|semantic_prior|depth_prior (the paper's Table 6)
  - _self_

fusion: cross_self       # cross_self (the paper: cross- then self-attention) | cross | concat (no attention)
grid: planes             # planes (tri-planes; ours for the CPU) | dense (3D volumes, memory ~ size^3)
field:
  _target_: semmap.neural.field.SemanticField
  _partial_: true        # the task adds the scene bounds, the class count and the feature width
  geo_resolutions: [0.24, 0.06]   # SNI-SLAM: geometry planes at 0.24 m and 0.06 m (K = 2 scales)
  app_resolutions: [0.24, 0.03]   # SNI-SLAM: colour and semantic planes at 0.24 m and 0.03 m
  channels: 16           # SNI-SLAM: 16 channels per plane
  hidden: 32             # SNI-SLAM: decoder hidden width
  truncation: 0.06       # SNI-SLAM: metres
  sdf_unit: 0.01         # ours: the density rule reads the SDF in centimetres, so alpha in the paper's [1, 10] is sharp
  alpha_geo: 1.0         # the paper: learnable, initialised in [1, 10] (ours: its low end)
  alpha_sem: 1.0
  grid: ${mapper.grid}
  fusion: ${mapper.fusion}
sampling:
  stratified: 32         # SNI-SLAM: 32 stratified samples per ray
  surface: 8             # SNI-SLAM: 8 near-surface samples
  band: 0.06             # ours: near-surface samples within +- the truncation of the observed depth
  coarse: 48             # ours: samples that find the surface when a view is rendered without depth
  near: 0.1              # metres
loss:
  ssim_rgb: 0.2          # ours: lambda_rgb, the SSIM share of the colour loss (the paper gives no value)
  ssim_sem: 0.2          # ours: lambda_sem, the same for the semantic loss
  ce_sem: 1.0            # ours: weight of the cross-entropy inside the semantic loss
  sdf: 1.0               # SNI-SLAM's SDF and free-space terms (ours to keep: 0 = the paper's four losses alone)
patches: 16              # ours: 16 patches of 8x8 = 1024 pixels per iteration (SNI-SLAM maps 4000 on a GPU)
patch_size: 8            # ours: pixels per patch side (SSIM needs patches, not single pixels)
grid_lr: 0.01            # ours: Adam rate of the feature planes
network_lr: 0.001        # ours: Adam rate of the decoders, attention and shape MLP
image_size: [120, 160]   # ours: frames are fitted at 160x120 on the CPU
heldout_every: 5         # every 5th posed frame is held out for evaluation
bounds: null             # [[x0, y0, z0], [x1, y1, z1]] metres; null = the box of the frames' depth and cameras
bounds_margin: 0.2       # metres added around that box
eval_scale: 0.5          # validation during fitting renders the held-out views at this fraction of their size
min_opacity: 0.5         # rendered pixels less opaque show nothing
log_images: 2            # held-out views shown as TensorBoard panels
mesh_resolution: 0.04    # metres: marching-cubes grid of DIR/mesh.ply
