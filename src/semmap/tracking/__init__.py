"""Pose sources: ground truth, trajectory files, and an ORB RGB-D tracking front end with map points.

The interface the map builders use (every source has it):

    source = hydra.utils.instantiate(cfg.poses.source)      # GroundTruthPoses, TrajectoryFilePoses, OrbTracker
    track = source.run(frames, progress=True)               # frames: a dataset or any sequence of RGBDFrame
    track.T_wc[i]        # (4,4) float64 camera-to-world of frames[i], or None: no pose (never a guessed one)
    track.has_pose(i)    # bool;  track.valid_indices() -> indices of frames with a pose
    track.trajectory(scene=None) -> Trajectory of the frames with a pose (one scene, or all)
    track.ground_truth[i]  # the frame's own T_wc (or None); track.ground_truth_trajectory(scene=None)
    track.info           # counts for the report: frames, with_pose, without_pose, lost, relocalised, segments ...
    track.segment[i]     # tracking segment of frames[i] (-1 without pose); poses of different segments are
                         # in different world frames unless anchored (see OrbTracker `anchor`)

    for i, T_wc in source.stream(frames): ...               # the same, frame by frame (T_wc or None)

One frame at a time (a SLAM loop that tracks a frame, maps it, then tracks the next): a session holds all the
state of one pass (for ORB: map points, keyframes, segments, counts); the source holds only settings.

    session = source.open()            # PoseStream; poses=file with align needs source.open(frames) (it fits
                                       # the alignment on the whole sequence first)
    T_wc = session.step(frame)         # (4,4) float64 or None, at once; session.index = frames stepped so far
    session.observations               # FrameObservations of the frame just stepped, or None (gt, file):
        .index                         # the frame's index in the session
        .point_ids   (M,) int64        # map point ids, stable for the session (= MapPoints.ids of the export)
        .keypoints   (M,) int64        # keypoint index within the frame
        .uv          (M,2) float32     # the keypoint's pixel (u, v) in this frame
        .positions_w (M,3) float64     # the points' world positions after the step
        .keyframe    bool              # the frame became a keyframe (then these are its MapPoints observations)
    session.keyframes, session.map_points()   # OrbStream: the keyframes and map so far
    track = session.finish()           # the PoseTrack of every frame stepped: what source.run(frames) gives
    for i, T_wc in session.steps(frames): ...   # step() over a sequence; run() is this loop and finish()

OrbTracker also fills, after `run`:

    track.keyframes      # frame indices (into `frames`) that became keyframes, increasing
    track.map_points     # MapPoints (tracking/map.py):
        .positions_w   (P,3) float64 world positions
        .descriptors   (P,32) uint8 ORB descriptor (of its most recent keyframe observation)
        .scene         list of P scene names;  .segment (P,) int64 tracking segment;  .colors (P,3) uint8 RGB
        .obs_point, .obs_frame, .obs_keypoint (O,) int64 and .obs_uv (O,2) float32: observation k says map point
                       obs_point[k] is keypoint obs_keypoint[k] of keyframe obs_frame[k] (a frame index into
                       `frames`), seen at pixel obs_uv[k] = (u, v)
        .observations(p) -> [(frame index, keypoint index, (u, v)), ...] for one point
        .num_observations (P,) int64
        .ids           (P,) int64 each point's id while tracking (FrameObservations.point_ids)
    track.keyframe_keypoints[frame index] -> (K,2) float32 pixels of all keypoints of that keyframe

Multi-scene datasets are tracked scene by scene (a new scene starts a new map and segment).
"""

from semmap.tracking.source import FrameObservations, PoseSource, PoseStream, PoseTrack

__all__ = ["FrameObservations", "PoseSource", "PoseStream", "PoseTrack"]
