"""Poses stream: one frame in, its pose out at once (PoseStream.step), with the same track as run() at the end."""

import numpy as np
import pytest
import torch

from semmap.errors import ConfigError
from semmap.formats.trajectory import write_tum
from semmap.geometry.alignment import apply_similarity
from semmap.geometry.se3 import invert, quat_to_matrix
from semmap.tracking.file import TrajectoryFilePoses
from semmap.tracking.gt import GroundTruthPoses
from semmap.tracking.orb import OrbTracker
from semmap.types import Trajectory

TIMING = ("tracking_seconds", "tracking_fps")


@pytest.fixture(scope="module")
def seven_frames(seven_scenes):
    return [seven_scenes[i] for i in range(len(seven_scenes))]


@pytest.fixture(scope="module")
def synthetic_frames(synthetic):
    return [synthetic[i] for i in synthetic.frame_indices(synthetic.scenes[0])][:20]


@pytest.fixture(scope="module")
def orb_run(seven_frames):
    return OrbTracker().run(seven_frames)


def same_pose(a, b) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and a.dtype == b.dtype == torch.float64
                                         and torch.equal(a, b))


def assert_same_track(a, b, timing_free: bool = True):
    """Two PoseTracks hold the same poses, frames, segments, keyframes and map, bit for bit."""
    assert len(a) == len(b)
    assert all(same_pose(x, y) for x, y in zip(a.T_wc, b.T_wc))
    assert torch.equal(a.timestamps, b.timestamps)
    assert a.scenes == b.scenes and a.frame_ids == b.frame_ids and a.segment == b.segment
    assert all((x is None and y is None) or torch.equal(x, y) for x, y in zip(a.ground_truth, b.ground_truth))
    drop = TIMING if timing_free else ()
    assert {k: v for k, v in a.info.items() if k not in drop} == {k: v for k, v in b.info.items() if k not in drop}
    assert a.keyframes == b.keyframes
    assert a.keyframe_keypoints.keys() == b.keyframe_keypoints.keys()
    assert all(np.array_equal(a.keyframe_keypoints[k], b.keyframe_keypoints[k]) for k in a.keyframe_keypoints)
    if a.map_points is None:
        assert b.map_points is None
        return
    p, q = a.map_points, b.map_points
    assert torch.equal(p.positions_w, q.positions_w) and p.scene == q.scene
    for name in ("descriptors", "segment", "colors", "obs_point", "obs_frame", "obs_keypoint", "obs_uv", "ids"):
        assert np.array_equal(getattr(p, name), getattr(q, name)), name


def test_orb_frames_stepped_one_by_one_give_the_poses_and_map_of_run(seven_frames, orb_run):
    session = OrbTracker().open()
    poses, observations = [], []
    for i, frame in enumerate(seven_frames):
        assert session.index == i
        poses.append(session.step(frame))  # the pose comes back before the next frame exists
        observations.append(session.observations)
        if i == 24:
            snapshot = session.finish()  # a snapshot mid-sequence does not disturb the session
            assert snapshot.keyframes == [k for k in orb_run.keyframes if k <= 24]
            assert all(same_pose(x, y) for x, y in zip(snapshot.T_wc, orb_run.T_wc[:25]))
    assert all(same_pose(T, U) for T, U in zip(poses, orb_run.T_wc))
    assert orb_run.info["with_pose"] == 50 and len(orb_run.keyframes) > 3
    track = session.finish()
    assert_same_track(track, orb_run)
    assert session.keyframes == orb_run.keyframes and len(session.map_points()) == len(orb_run.map_points)

    # what each step exposes: the map points seen in that frame, with the pixels of their keypoints
    points = track.map_points
    row_of = {int(pid): row for row, pid in enumerate(points.ids)}
    for i, obs in enumerate(observations):
        m = len(obs)
        assert obs.index == i and m > 0
        assert obs.point_ids.shape == (m,) and obs.point_ids.dtype == np.int64
        assert obs.keypoints.shape == (m,) and obs.keypoints.dtype == np.int64
        assert obs.uv.shape == (m, 2) and obs.uv.dtype == np.float32
        assert obs.positions_w.shape == (m, 3) and obs.positions_w.dtype == np.float64
        assert np.unique(obs.keypoints).size == m and np.unique(obs.point_ids).size == m
        assert obs.keyframe == (i in track.keyframes)
        # the points project with the step's pose onto their keypoints (pixel noise grows with the octave)
        T_cw = invert(poses[i]).numpy()
        p = obs.positions_w @ T_cw[:3, :3].T + T_cw[:3, 3]
        K = seven_frames[i].K.numpy()
        uv = p[:, :2] / p[:, 2:] * np.diag(K)[:2] + K[:2, 2]
        assert np.median(np.abs(uv - obs.uv).max(1)) < 2.0
        if obs.keyframe:
            # a keyframe's observations are its MapPoints observations (less the points culled since)
            assert np.array_equal(obs.uv, track.keyframe_keypoints[i][obs.keypoints])
            sel = points.obs_frame == i
            alive = np.isin(obs.point_ids, points.ids)
            assert sorted(points.ids[points.obs_point[sel]].tolist()) == sorted(obs.point_ids[alive].tolist())
            kp = dict(zip(obs.point_ids.tolist(), obs.keypoints.tolist()))
            assert all(kp[int(points.ids[pt])] == k for pt, k in zip(points.obs_point[sel], points.obs_keypoint[sel]))
            assert alive.mean() > 0.5
    # positions are those after the step: after the last step, those of the exported map
    last = observations[-1]
    alive = [j for j, pid in enumerate(last.point_ids.tolist()) if pid in row_of]
    rows = [row_of[int(last.point_ids[j])] for j in alive]
    assert len(rows) > 0 and np.array_equal(points.positions_w.numpy()[rows], last.positions_w[alive])


def test_orb_sessions_hold_all_the_state_interleaved_sessions_do_not_interfere(seven_frames, synthetic_frames):
    # a SLAM loop tracks one frame, maps, tracks the next: two sessions of one tracker stepped in turn give the
    # tracks of two separate runs
    tracker = OrbTracker()
    a, b = tracker.open(), tracker.open()
    for fa, fb in zip(seven_frames[:20], synthetic_frames):
        a.step(fa)
        b.step(fb)
    assert_same_track(a.finish(), OrbTracker().run(seven_frames[:20]))
    assert_same_track(b.finish(), OrbTracker().run(synthetic_frames))


def test_a_lost_frame_steps_to_none_with_no_observations(seven_frames):
    black = seven_frames[5].with_(rgb=torch.zeros_like(seven_frames[5].rgb),
                                  depth=torch.zeros_like(seven_frames[5].depth), frame_id="black")
    session = OrbTracker().open()
    for frame in seven_frames[:5]:
        assert session.step(frame) is not None
    assert session.step(black) is None
    assert len(session.observations) == 0 and session.observations.index == 5
    assert session.step(seven_frames[6]) is not None and len(session.observations) > 30
    assert session.finish().info["lost_frames"] == [5]


def test_stream_and_steps_are_the_loop_over_step(seven_frames, orb_run):
    streamed = list(OrbTracker().stream(seven_frames[:8]))
    assert [i for i, _ in streamed] == list(range(8))
    assert all(same_pose(T, orb_run.T_wc[i]) for i, T in streamed)
    session = OrbTracker().open()
    assert [i for i, _ in session.steps(seven_frames[:8])] == list(range(8))
    assert session.keyframes == [k for k in orb_run.keyframes if k < 8] and len(session.map_points()) > 0


def step_all(session, frames):
    out = [session.step(frame) for frame in frames]
    assert session.observations is None  # gt and file sources keep no map points
    return out, session.finish()


def test_gt_frames_stepped_one_by_one(seven_scenes):
    frames = [seven_scenes[i] for i in range(12)]
    frames[4] = frames[4].with_(T_wc=None)
    poses, track = step_all(GroundTruthPoses().open(), frames)
    assert poses[4] is None and all(torch.equal(poses[i], frames[i].T_wc.double()) for i in range(12) if i != 4)
    assert_same_track(track, GroundTruthPoses().run(frames))


def test_file_frames_stepped_one_by_one_by_timestamp_and_aligned(tmp_path, seven_scenes):
    frames = [seven_scenes[i] for i in range(len(seven_scenes))]
    gt = GroundTruthPoses().run(frames).trajectory()
    keep = [i for i in range(50) if i not in (3, 40)]
    path = write_tum(tmp_path / "traj.txt", Trajectory(gt.timestamps[keep] + 0.004, gt.T_wc[keep]))
    source = TrajectoryFilePoses(str(path))
    poses, track = step_all(source.open(), frames)
    assert poses[3] is None and poses[40] is None and track.info["without_pose"] == 2
    assert_same_track(track, TrajectoryFilePoses(str(path)).run(frames))

    # Sim(3): the alignment is fitted on the sequence when the session opens, then each step is aligned at once
    R = quat_to_matrix(torch.tensor([0.2, 0.1, -0.4, 0.9], dtype=torch.float64))
    t, s = torch.tensor([1.0, -2.0, 0.3], dtype=torch.float64), 0.42
    scaled = write_tum(tmp_path / "mono.txt", Trajectory(gt.timestamps, apply_similarity(gt.T_wc, R, t, s)))
    session = TrajectoryFilePoses(str(scaled), align="sim3").open(frames)
    first = session.step(frames[0])
    assert torch.allclose(first[:3, 3], frames[0].T_wc[:3, 3].double(), atol=1e-5)
    poses, track = step_all(session, frames[1:])
    assert_same_track(track, TrajectoryFilePoses(str(scaled), align="sim3").run(frames))
    with pytest.raises(ConfigError, match=r"poses.align=sim3 needs the whole sequence first: open\(frames\)"):
        TrajectoryFilePoses(str(scaled), align="sim3").open()
