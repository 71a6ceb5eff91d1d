# The Sem-SLAM field (seeds/sem-slam-nerf-semantic-slam.txt, section 3). Where the paper gives no size we take
# SNI-SLAM's (CVPR 2024), marked "SNI-SLAM"; our own choices, mostly to fit the CPU, are marked "ours".
defaults:
  - weights: depth_prior   # mapper/weights=balanced|semantic_prior|depth_prior (the paper's Table 6)
  - _self_

fusion: cross_self       # cross_self (the paper: cross- then self-attention) | cross | concat (no attention)
grid: planes             # planes (tri-planes summed, as SNI-SLAM; ours for the CPU) | planes_product (multiplied, as
                         # K-Planes) | dense (3D volumes, memory ~ size^3); the coarse geometry scale stays a
                         # volume (field.geo_grid)
compile: false           # ours: torch.compile the shape MLP, fusion and decoders (needs a C++ compiler; the first
                         # calls compile, ~30 s on a cold cache); on 2 cores a mapping iteration ~25% faster
field:
  _target_: semmap.neural.field.SemanticField
  _partial_: true        # the task adds the scene bounds, the class count and the feature width
  geo_resolutions: [0.12, 0.06]   # K = 2 scales: ours 0.12 m (a dense volume, see geo_grid; SNI-SLAM: planes at
                                  # 0.24 m), SNI-SLAM's 0.06 m planes
  app_resolutions: [0.24, 0.03]   # SNI-SLAM: colour and semantic planes at 0.24 m and 0.03 m
  channels: 16           # SNI-SLAM: 16 channels per plane
  hidden: 32             # SNI-SLAM: decoder hidden width
  truncation: 0.06       # SNI-SLAM: metres
  sdf_unit: 0.01         # ours: the density rule reads the SDF in centimetres, so alpha in the paper's [1, 10] is sharp
  alpha_geo: 1.0         # the paper: learnable, initialised in [1, 10] (ours: its low end)
  alpha_sem: 1.0
  grid: ${mapper.grid}
  geo_grid: [dense, "${mapper.grid}"] # ours: the geometry grids' kind per scale (null: mapper.grid for all; or one
                         # kind, e.g. planes_product). A coarse volume beside fine planes: planes alone share each feature
                         # along an axis and left thin surfaces floating in free space (the 60-frame synthetic room:
                         # depth L1 3.9 -> 3.2 cm, held-out mIoU 75.7 -> 81.1%, 0.12 m volume: 2.7 M parameters)
  fusion: ${mapper.fusion}
sampling:
  stratified: 16         # ours (SNI-SLAM: 32 stratified samples per ray); with 512 rays an iteration takes ~100 ms
                         # here, and 1200 of them fit a better field than 400 of 1024 rays x 32 + 8 in less time
  surface: 8             # SNI-SLAM: 8 near-surface samples
  band: 0.06             # ours: near-surface samples within +- the truncation of the observed depth
  coarse: 64             # ours: samples that find the surface when a view is rendered without depth (48 -> 64:
                         # held-out depth L1 of the same online runs 3.38 -> 3.08 cm on the synthetic room, 4.35 ->
                         # 3.55 cm on 7-Scenes, for ~25% more rendering time; 96: 3.02 and 3.31 cm at twice the time)
  near: 0.1              # metres
  render_stratified: 0   # ours: samples over the whole ray beside the near-surface ones when a view is rendered
                         # without depth (mapping draws `stratified`). 0 renders the band around the surface the
                         # coarse pass found: the field's signed distance in free space falls short of the truncation
                         # (5% of samples under 3-4.5 cm), and 16 such samples in front of the surface pulled the
                         # rendered depth near
                         # (held-out depth L1 of the room's online runs, seeds 0/1/2: 3.08/3.23/4.57 -> 2.89/2.53/
                         # 3.07 cm with labels=gt; mIoU within 0.6 points)
loss:
  ssim_rgb: 0.2          # ours: lambda_rgb, the SSIM share of the colour loss (the paper gives no value)
  ssim_sem: 0.2          # ours: lambda_sem, the same for the semantic loss
  ce_sem: 1.0            # ours: weight of the cross-entropy inside the semantic loss
  sdf: 1.0               # SNI-SLAM's SDF and free-space terms (ours to keep: 0 = the paper's four losses alone)
  sem_moves_surface: false # ours: whether the semantic loss reaches the signed distance through the semantic density
                         # (true) or only through the features the heads share (false: the semantics are rendered
                         # with weights of the detached SDF; room, 6 seeds, constant velocity: depth L1
                         # 2.92 -> 2.57 cm with labels=gt, 2.63 -> 2.55 cm with salt-and-pepper 0.3 at 1.8 points
                         # less mIoU there; ATE within the seeds' spread)
  sem_trains_shared: true # whether the semantic loss trains the appearance, geometry and shape parts of the fused
                         # feature its head reads (true: the paper's one loss over shared features) or only the
                         # semantic part h_sem (false, ours). false on the room, 6 seeds, constant velocity: ATE 1.50
                         # -> 1.31 cm with labels=gt (1.50 -> 1.50 with salt-and-pepper 0.3), mIoU 67.3 -> 58.7%
                         # (65.3 -> 61.3%): the semantics need the shared features, so true stays
patches: 8               # ours: 8 patches of 8x8 = 512 pixels per iteration (SNI-SLAM maps 4000 on a GPU)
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
# Online tracking and mapping (evaluate.py task=semslam; the paper's section 3.4)
online_margin: 2.0       # ours: metres around the first frame's box when mapper.bounds is null (a live system
                         # knows only its first view; depth beyond the box cannot be mapped)
tracking:                # poses=semslam: each new frame's pose, the field frozen
  mode: surface          # ours: surface (the losses at the observed surface points, one query per pixel) | render (the paper: rendered losses)
  optimizer: gauss_newton # ours: damped Gauss-Newton on the surface loss (neural/gauss_newton.py) | adam (SNI-SLAM;
                         # give it iterations=30): on the 60-frame synthetic room 3.8 cm ATE instead of 6.6, on
                         # 7-Scenes 1.6 cm as Adam, in a third of the time (one field query per iteration, no backward)
  iterations: 8          # SNI-SLAM's count (it tracks with Adam); 8 Gauss-Newton steps suffice on our runs
  pixels: 768            # ours (SNI-SLAM: 2000 pixels)
  patches: 4             # mode render: 4 patches of 8x8 = 256 pixels (ours)
  patch_size: 8
  lr_translation: 0.01   # ours (SNI-SLAM: 0.002), decayed to a tenth along a cosine
  lr_rotation: 0.005     # ours (SNI-SLAM: 0.001)
  stratified: 8          # ours: fewer samples along the ray than mapping (SNI-SLAM tracks with its 32 + 8)
  surface: 8             # SNI-SLAM: near-surface samples
  velocity_window: 4     # ours: the constant-velocity guess is the mean motion per frame over the last 4 good frames
                         # (measured: with the last step alone, 1 cm of tracking noise becomes a 2 cm guess error and
                         # the track is lost by frame 17 of the synthetic room; over 4 it holds)
  min_inside: 0.25       # ours: a frame with under this share of its observed points inside the field's box fails
  rgb_scale: 0.1         # ours: tracking weighs the loss terms as mapping (mapper.weights) times these: measured on
  sem_scale: 0.25        # a field mapped with known poses, colour and semantics at full weight pull the tracked
  depth_scale: 2.5       # pose 1-2 cm off the truth, depth alone 0.3-0.6 cm (the CPU field's colour is blurred)
  max_loss_ratio: 1.05   # ours: a frame fails when its loss at the tracked pose exceeds 1.05x that at the guess
  max_translation: 0.1   # ours: ... or the pose moves more than 10 cm ...
  max_rotation_deg: 10.0 # ours: ... or 10 degrees from the constant-velocity guess ...
  gradient_step: 0.01    # ours: metres of the central differences of optimizer gauss_newton
  prior_translation: null # ours: gauss_newton's motion prior around the guess, standard deviation in metres (0: none;
  prior_rotation_deg: null # null: 1 cm and 0.5 degrees with guess=orb, which needs it, and none with constant_velocity)
  frame_rgb: null         # ours: gauss_newton also matches each point's colour to the last good frame's pixels (its
                         # image is sharp where the field's colour is blurred; DVO-SLAM's direct alignment); the weight
                         # beside the depth term's 1.0 (mapper.weights.depth x depth_scale); 0: off; null: 30 with
                         # optimizer gauss_newton, 0 with adam (the room, 6 seeds, constant velocity: mean ATE 2.64 ->
                         # 1.50 cm with labels=gt, 2.86 -> 1.50 with salt-and-pepper 0.3; 7-Scenes 1.60 -> 0.67)
  guess: constant_velocity # constant_velocity (SNI-SLAM) | orb (ours: our ORB front end's (settings: poses.orb) motion on the
                         # full-size frames, ~30 ms a frame, moves the last pose; constant velocity where ORB has none)
  max_loss_growth: null  # ours: a number n: ... or its loss is over n times the median of the last ten tracked frames
                         # ("the map is lost"); null: off. With 1.5 (the old default) the fast turns of scene0001_00
                         # were lost: frames turning onto unmapped space failed at good poses and went unmapped
                         # (frame_rgb 10: 16.4 cm ATE, 8 failures; off, at 30: 1.53 cm, none); at frame_rgb 30 it also
                         # lost the room's seed 3 (51 cm; off: 1.27 cm)
  agree_translation: 0.02 # ours: with guess=orb and max_loss_growth set, a frame over it is kept when its pose lies
  agree_rotation_deg: 1.0 # within 2 cm / 1 degree of ORB's guess (two trackers agree: the view met thin map)
mapping:
  first_iterations: 100  # ours (SNI-SLAM: 1000 on the first frame)
  iterations: 12         # ours (SNI-SLAM: 15); the Gauss-Newton tracker left time for 12 instead of 8 at ~1 frame/s
  every: 3               # ours: map every 3rd frame
  window: 5              # SNI-SLAM: the current frame and 4 keyframes
  keyframe_every: 5      # ours: every 5th frame (not held out, not failed) becomes a keyframe
  selection: recent      # recent (the last keyframes) | random (a random draw from all keyframes)
  patches: 8             # ours: 8 patches of 8x8 = 512 pixels (SNI-SLAM: 4000)
  patch_size: 8
  stratified: 16         # ours: samples per ray while mapping online (SNI-SLAM: 32; fitting uses mapper.sampling)
  surface: 8             # SNI-SLAM: near-surface samples
  joint_poses: false     # SNI-SLAM (joint_opt): the tracked poses of the mapped views move with the field (a bundle
                         # adjustment over the window; the first frame stays put); off here, see docs/semslam-measurements.md
  pose_lr: 0.001         # SNI-SLAM: Adam rate of those pose updates (metres and radians)
