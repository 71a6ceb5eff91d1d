# poses=orb: our ORB RGB-D tracking front end (src/semmap/tracking/orb.py); keeps map points and observations
name: orb
n_features: 1000
anchor: gt          # gt: a segment starts at its first frame's ground-truth pose (if any); identity: at identity
source:
  _target_: semmap.tracking.orb.OrbTracker
  extractor:
    _target_: semmap.tracking.features.OrbExtractor
    n_features: ${...n_features}
    scale_factor: 1.2
    n_levels: 8
    fast_threshold: 20       # starting FAST threshold ...
    min_fast_threshold: 5    # ... lowered down to this on weakly textured frames
    min_fraction: 0.6        # of n_features: fewer keypoints than this -> detect again with a lower threshold
  min_depth: 0.1             # metres: keypoint depth accepted in (min_depth, max_depth)
  max_depth: ${data.max_depth}
  depth_sigma: [0.002, 0.003]   # depth noise a + b z^2 (m), weights depth in the pose refinement and fusion
  search_radius: 15.0        # pixels around the motion-model prediction
  refine_radius: 4.0         # pixels around the first pose estimate
  max_hamming: 64            # bits
  ratio: 0.9                 # best / second-best Hamming distance
  ransac_threshold: 4.0      # pixels (cv2.solvePnPRansac)
  ransac_iterations: 100
  min_inliers: 30            # fewer: the frame is lost
  relocalise_min_inliers: 50
  keyframe_ratio: 0.9        # new keyframe when inliers < ratio x those of the frame after the last keyframe ...
  keyframe_translation: 0.05 # ... or the camera moved this far (m) from it ...
  keyframe_rotation_deg: 5.0 # ... or turned this much ...
  keyframe_max_gap: 10       # ... or this many frames passed
  local_keyframes: 8         # map points of the last N keyframes are matched
  min_init_points: 100       # keypoints with depth needed to start a map
  cull_min_found_ratio: 0.25
  cull_min_observations: 2   # a new point not seen by 2 keyframes within 2 more keyframes is removed
  max_lost: 5                # lost frames in a row before a new segment (fresh map) starts
  anchor: ${..anchor}
