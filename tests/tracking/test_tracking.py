"""The ORB RGB-D front end on synthetic and real frames: accuracy, map points, loss handling."""

import cv2
import numpy as np
import pytest
import torch

from semmap.errors import ConfigError
from semmap.evaluation.trajectory import evaluate_trajectory
from semmap.geometry.se3 import invert
from semmap.tracking.features import OrbExtractor, keypoint_depth, to_gray
from semmap.tracking.orb import OrbTracker, hamming

ATE_GOAL = 0.01  # metres: the goal on synthetic scenes and on the 7-Scenes frames


def ate(track, align="se3"):
    return evaluate_trajectory(track.trajectory(), track.ground_truth_trajectory(), align)


@pytest.fixture(scope="module")
def seven_frames(seven_scenes):
    return [seven_scenes[i] for i in range(len(seven_scenes))]


@pytest.fixture(scope="module")
def seven_track(seven_frames):
    return OrbTracker().run(seven_frames)


@pytest.fixture(scope="module")
def synthetic_frames(synthetic):
    return [synthetic[i] for i in synthetic.frame_indices(synthetic.scenes[0])]


@pytest.fixture(scope="module")
def synthetic_track(synthetic_frames):
    return OrbTracker().run(synthetic_frames)


def test_tracks_a_synthetic_scene_under_1cm(synthetic_track):
    report = ate(synthetic_track)
    assert synthetic_track.info["lost"] == 0
    assert report["matched"] == 36
    assert report["ate_rmse"] < ATE_GOAL, report
    # anchored at the first ground-truth pose, it is accurate without any alignment too
    assert ate(synthetic_track, "none")["ate_rmse"] < 2 * ATE_GOAL


@pytest.mark.slow
def test_tracks_every_synthetic_scene_under_1cm(synthetic):
    for scene in synthetic.scenes:
        frames = [synthetic[i] for i in synthetic.frame_indices(scene)]
        track = OrbTracker().run(frames)
        assert track.info["lost"] == 0, scene
        assert ate(track)["ate_rmse"] < ATE_GOAL, scene


def test_tracks_the_real_7scenes_frames_under_1cm(seven_track):
    report = ate(seven_track)
    assert seven_track.info["with_pose"] == 50 and seven_track.info["lost"] == 0
    # measured 0.46 cm (SE(3)-aligned); ORB-SLAM2 reports 1-2 cm on TUM fr1/desk, fr2/desk, fr3/office
    assert report["ate_rmse"] < ATE_GOAL, report
    assert report["rpe_rot_rmse_deg"] < 0.5


@pytest.mark.parametrize("which", ["synthetic_track", "seven_track"])
def test_map_points_carry_at_least_two_observations_on_average(which, request):
    track = request.getfixturevalue(which)
    points = track.map_points
    assert len(points) > 500
    assert points.num_observations.mean() >= 2.0
    assert points.num_observations.min() >= 1
    assert track.info["mean_observations"] == pytest.approx(points.num_observations.mean())


@pytest.mark.parametrize("which, frames_name", [("synthetic_track", "synthetic_frames"),
                                                ("seven_track", "seven_frames")])
def test_observations_agree_with_keyframes_and_geometry(which, frames_name, request):
    track, frames = request.getfixturevalue(which), request.getfixturevalue(frames_name)
    points = track.map_points
    assert set(np.unique(points.obs_frame).tolist()) <= set(track.keyframes)
    assert track.keyframes == sorted(track.keyframes) and track.keyframes[0] == 0
    for frame in np.unique(points.obs_frame):
        sel = points.obs_frame == frame
        keypoints = track.keyframe_keypoints[int(frame)]
        assert np.array_equal(points.obs_uv[sel], keypoints[points.obs_keypoint[sel]])
        # no keypoint of a keyframe observes two map points
        assert np.unique(points.obs_keypoint[sel]).size == int(sel.sum())
    # map points project, with the tracked pose of an observing keyframe, near the observed pixel and onto the
    # depth measured there
    reproj, depth_err = [], []
    for frame in track.keyframes[::3]:
        sel = np.nonzero(points.obs_frame == frame)[0]
        f = frames[frame]
        T_cw = invert(track.T_wc[frame])
        p = points.positions_w[points.obs_point[sel]] @ T_cw[:3, :3].T + T_cw[:3, 3]
        uv = p[:, :2] / p[:, 2:] * torch.diagonal(f.K)[:2] + f.K[:2, 2]
        reproj.append((uv.numpy() - points.obs_uv[sel]).__abs__().max(1))
        d = f.depth[0].numpy()[np.rint(points.obs_uv[sel, 1]).astype(int), np.rint(points.obs_uv[sel, 0]).astype(int)]
        ok = d > 0
        depth_err.append(np.abs(p[:, 2].numpy()[ok] - d[ok]))
    reproj, depth_err = np.concatenate(reproj), np.concatenate(depth_err)
    assert np.median(reproj) < 1.0, np.median(reproj)
    assert np.median(depth_err) < 0.01, np.median(depth_err)
    assert points.descriptors.shape == (len(points), 32) and points.descriptors.dtype == np.uint8
    assert len(points.observations(0)) == points.num_observations[0]


def test_descriptors_are_the_orb_descriptors_of_the_last_observation(seven_track, seven_frames):
    points = seven_track.map_points
    last = seven_track.keyframes[-1]
    frame = seven_frames[last]
    orb = cv2.ORB_create(nfeatures=1000, scaleFactor=1.2, nlevels=8, edgeThreshold=19, fastThreshold=20)
    keypoints, descriptors = orb.detectAndCompute(to_gray(frame.rgb), None)
    assert np.allclose(np.array([k.pt for k in keypoints]), seven_track.keyframe_keypoints[last])
    sel = points.obs_frame == last
    assert np.array_equal(points.descriptors[points.obs_point[sel]], descriptors[points.obs_keypoint[sel]])


def test_adaptive_fast_threshold_finds_features_on_weak_texture(seven_frames):
    frame = seven_frames[0]
    flat = to_gray(frame.rgb * 0.15 + 0.38)  # a washed-out, low-contrast image
    fixed = cv2.ORB_create(nfeatures=1000, fastThreshold=20)
    assert len(fixed.detect(flat, None)) < 50
    extractor = OrbExtractor(n_features=1000)
    feats = extractor(flat, frame.depth[0].numpy(), 0.1, 8.0)
    assert feats.fast_threshold < 20
    assert len(feats) >= 600
    assert extractor.threshold < 20  # carried to the next frame
    extractor(to_gray(frame.rgb), frame.depth[0].numpy(), 0.1, 8.0)
    assert extractor.threshold > feats.fast_threshold  # and raised again on a textured frame


def test_keypoint_depth_rejects_holes_edges_and_range():
    depth = np.full((40, 40), 2.0, np.float32)
    depth[:, 20:] = 3.0  # a depth edge at column 20
    depth[5, 5] = 0.0  # a hole
    depth[30:, :10] = 9.0  # beyond range
    uv = np.array([[10, 10], [19, 10], [20, 10], [5, 5], [6, 6], [5, 35], [30, 30]], np.float32)
    d = keypoint_depth(depth, uv, 0.1, 8.0)
    assert d.tolist() == [2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0]


@pytest.mark.parametrize("kwargs, message", [
    ({"n_features": None}, "poses.n_features must be a whole number >= 50, got None"),
    ({"n_features": 10}, "poses.n_features must be a whole number >= 50, got 10"),
    ({"scale_factor": "big"}, "poses.source.extractor.scale_factor must be in (1, 2), got 'big'"),
    ({"n_levels": 0}, "poses.source.extractor.n_levels must be a whole number >= 1, got 0"),
    ({"min_fast_threshold": 30}, "poses.source.extractor.min_fast_threshold must be a whole number in "
                                 "1..fast_threshold (20), got 30"),
    ({"min_fraction": float("nan")}, "poses.source.extractor.min_fraction must be in (0, 1], got nan"),
])
def test_bad_extractor_settings_are_config_errors_naming_the_key(kwargs, message):
    with pytest.raises(ConfigError) as error:
        OrbExtractor(**kwargs)
    assert str(error.value) == message


def test_bad_anchor_is_a_config_error():
    with pytest.raises(ConfigError) as error:
        OrbTracker(anchor="foo")
    assert str(error.value) == "poses.anchor must be one of gt, identity, got 'foo'"


def test_numpy_pin_covers_bitwise_count():
    """tracking/orb.py's hamming() uses np.bitwise_count (numpy >= 2.0): pyproject must not allow older."""
    import re
    import tomllib

    from conftest import REPO

    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    (pin,) = [d for d in deps if re.match(r"numpy\b", d)]
    lowest = re.fullmatch(r"numpy\s*(>=|==)\s*(\d+)\.(\d+).*", pin)
    assert lowest is not None, pin
    assert (int(lowest[2]), int(lowest[3])) >= (2, 0), pin
    a = np.array([[0b1011, 0xFF]], dtype=np.uint8)
    assert hamming(a, np.zeros_like(a)).tolist() == [11]


def test_lost_frame_gets_no_pose_and_tracking_recovers(seven_frames):
    black = seven_frames[20].with_(rgb=torch.zeros_like(seven_frames[20].rgb),
                                   depth=torch.zeros_like(seven_frames[20].depth), frame_id="black")
    frames = seven_frames[:20] + [black] + seven_frames[20:30]
    track = OrbTracker().run(frames)
    assert track.T_wc[20] is None and not track.has_pose(20)
    assert track.info["lost"] == 1 and track.info["lost_frames"] == [20]
    assert track.info["segments"] == 1
    assert all(track.has_pose(i) for i in range(len(frames)) if i != 20)
    report = ate(track)
    assert report["matched"] == 30 and report["ate_rmse"] < ATE_GOAL


def test_unrelated_frames_are_lost_then_a_new_segment_starts(seven_frames, synthetic_frames):
    # the same "scene" suddenly shows something else: no pose may be guessed, a new map starts after max_lost
    intruders = [f.with_(scene=seven_frames[0].scene) for f in synthetic_frames[:12]]
    frames = seven_frames[:15] + intruders
    tracker = OrbTracker(max_lost=5)
    track = tracker.run(frames)
    assert all(track.has_pose(i) for i in range(15))
    assert not any(track.has_pose(i) for i in range(15, 20))
    assert track.info["lost"] == 5 and track.info["restarts"] == 1 and track.info["segments"] == 2
    assert all(track.has_pose(i) and track.segment[i] == 1 for i in range(20, len(frames)))
    assert set(track.map_points.segment.tolist()) == {0, 1}
    # the new segment is anchored at its first frame's ground truth and tracks it
    est = track.trajectory(segment=1)
    ref = track.ground_truth_trajectory()
    assert evaluate_trajectory(est, ref.subset(slice(20, None)), "none")["ate_rmse"] < ATE_GOAL


def test_stream_gives_poses_frame_by_frame_and_the_map_so_far(seven_frames, seven_track):
    session = OrbTracker().open()
    streamed = list(session.steps(seven_frames[:12]))
    assert [i for i, _ in streamed] == list(range(12))
    for i, T_wc in streamed:
        assert torch.equal(T_wc, seven_track.T_wc[i])
    assert session.keyframes == [k for k in seven_track.keyframes if k < 12]
    assert len(session.map_points()) > 0


def test_a_kidnapped_camera_is_relocalised_against_the_keyframes(synthetic_frames):
    # after 30 frames the camera jumps back ~0.75 m along its path: the motion model fails, relocalisation by
    # descriptor matching against the segment's map points and PnP-RANSAC without a prior finds the pose
    frames = synthetic_frames[:30] + synthetic_frames[5:8]
    track = OrbTracker().run(frames)
    assert track.info["relocalised"] == 1 and track.info["lost"] == 0 and track.info["segments"] == 1
    for i in (30, 31, 32):
        assert (track.T_wc[i][:3, 3] - frames[i].T_wc[:3, 3]).norm() < 0.01
