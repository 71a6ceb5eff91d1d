# Map building for task=maps. The seed's trade-off parameters: rescale r and crop c of the prediction grid,
# keyframe skip s (one inference frame in every s keyframes); width w is the segmenter checkpoint's and CRF
# iterations I is crf.iterations.
methods: [single_view, multi_view, bayes, max]   # bayes and max are built at every resolution
resolutions: [0.02, 0.04, 0.08]                  # metres
rescale: 1.0          # r: the prediction grid is the (cropped) frame resized by r
crop: 1.0             # c: the central fraction c of each side of the frame is segmented
skip: 1               # s: one inference frame in every s keyframes
keyframe_every: 2     # poses=gt|file: every n-th frame with a pose is a keyframe (poses=orb: the tracker's)
min_depth: 0.1        # metres; pixels with depth outside [min_depth, max_depth] are left out and counted
max_depth: ${data.max_depth}
max_range: -1.0       # OctoMap's maxrange for the voxel maps (m): longer rays only clear free space; -1 = none
max_jump_m: 0.5       # a pose that moves more than this per frame from the last accepted one ...
max_jump_deg: 30.0    # ... or turns more than this is a teleport: the frame is skipped and counted
occupancy:
  _target_: semmap.mapping.occupancy.OccupancyModel
  prob_hit: 0.7
  prob_miss: 0.4
  clamp_min: 0.1192
  clamp_max: 0.971
  occupancy_threshold: 0.5
# Free-space ray casting: every ray whole, exactly as OctoMap's insertPointCloud (coherence: null), or
# skipping the stretches of rays that neighbouring rays of the frame cross (CoherentRays; benchmarks/
# bench_mapping.py measures its agreement with OctoMap).
coherence:
  _target_: semmap.geometry.coherent_rays.CoherentRays
  strides: [8, 4, 2]
  window: 1.5
  margin: 1.0
  flat_skip: 4.0
  finest_tail: 1.0
# The maps map.methods can name. A builder with a `resolution` key is built at every size of map.resolutions
# (report keys bayes_0.02, max_0.04, ...); the others once, under their name. Every map follows the map protocol
# (semmap/mapping/protocol.py): integrate(observation), render(K, T_wc, H, W), elements(), nbytes(), export().
builders:
  single_view:
    _target_: semmap.mapping.single_view.SingleViewMap
    keep_probs: true
  multi_view:
    _target_: semmap.mapping.multi_view.MultiViewMap
    floor: 1.0e-6
  bayes:
    _target_: semmap.mapping.voxel_map.VoxelMap
    resolution: ${map.resolutions[0]}  # built at each of map.resolutions (this key marks it so)
    fusion:
      _target_: semmap.mapping.fusion.BayesFusion
      num_classes: ${classes.num_classes}
      floor: 1.0e-4
      dtype: float32         # float32 | float16 (the label state in half the bytes)
      top_k: null            # null keeps every class; k keeps the k most probable per voxel and a rest mass
    occupancy: ${map.occupancy}
    max_range: ${map.max_range}
    coherence: ${map.coherence}
    write_octomap: true      # export writes OctoMap .bt (occupancy) and .ot (ColorOcTree, class colours) too
    device: ${device}
    block_bits: 2            # voxels stored in blocks of 4^3 (2**block_bits a side)
  bayes_f16:                 # the Bayesian map with its label state in float16 (half the bytes per labelled voxel)
    _target_: semmap.mapping.voxel_map.VoxelMap
    resolution: ${map.resolutions[0]}
    fusion:
      _target_: semmap.mapping.fusion.BayesFusion
      num_classes: ${classes.num_classes}
      floor: ${map.builders.bayes.fusion.floor}
      dtype: float16
      top_k: null
    occupancy: ${map.occupancy}
    max_range: ${map.max_range}
    coherence: ${map.coherence}
    write_octomap: false
    device: ${device}
  bayes_topk:                # the Bayesian map keeping the top_k classes per voxel and one rest mass (float16)
    _target_: semmap.mapping.voxel_map.VoxelMap
    resolution: ${map.resolutions[0]}
    fusion:
      _target_: semmap.mapping.fusion.BayesFusion
      num_classes: ${classes.num_classes}
      floor: ${map.builders.bayes.fusion.floor}
      dtype: float16
      top_k: 4
    occupancy: ${map.occupancy}
    max_range: ${map.max_range}
    coherence: ${map.coherence}
    write_octomap: false
    device: ${device}
  max:
    _target_: semmap.mapping.voxel_map.VoxelMap
    resolution: ${map.resolutions[0]}
    fusion:
      _target_: semmap.mapping.fusion.MaxFusion
      num_classes: ${classes.num_classes}
      decay: 0.9
    occupancy: ${map.occupancy}
    max_range: ${map.max_range}
    coherence: ${map.coherence}
    write_octomap: false     # the same occupancy as bayes: written once
    device: ${device}
  semslam:                   # the Sem-SLAM field (map.methods=[...,semslam]); train it with train.py experiment=semslam
    _target_: semmap.neural.map.NeuralFieldMap
    num_classes: ${classes.num_classes}
    ckpt_path: ${map.semslam.ckpt_path}
    iterations: ${map.semslam.iterations}
    render_scale: ${map.semslam.render_scale}
    element_resolution: ${map.semslam.element_resolution}
    mesh_resolution: ${map.semslam.element_resolution}
    device: ${device}
semslam:
  ckpt_path: null          # a field from train.py experiment=semslam (its scene); null = fit one to the observations
  iterations: 300          # fitting iterations when there is no checkpoint (ours)
  render_scale: 0.25       # views are rendered at this fraction of their size and brought up to it (CPU cost)
  element_resolution: 0.05 # metres: marching-cubes grid of the field's surface points and mesh
# A user's own maps, by config alone: +map.extra.mine._target_=pkg.module.MyMap (reported under "mine").
extra: {}
