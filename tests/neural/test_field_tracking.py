"""Tracking against a frozen field: a planted pose offset of a few centimetres and degrees is recovered on a field
fitted with ground-truth poses; a guess far off is reported as a failure, not kept; the pose algebra is exact."""

import math
from dataclasses import replace

import pytest
import torch
from kornia.geometry.liegroup import So3

from semmap.geometry.se3 import invert
from semmap.labels import GroundTruthLabels
from semmap.neural.batch import FieldView
from semmap.neural.bounds import bounds_from_views
from semmap.neural.evaluate import resized_view
from semmap.neural.field import SemanticField
from semmap.neural.losses import LossWeights
from semmap.neural.online import FrameRecord, MappingSettings, OnlineSLAM, select_window
from semmap.neural.optimise import Sampling, fit_views, make_optimizer
from semmap.neural.gauss_newton import linearise
from semmap.neural.tracking import (TrackingSettings, constant_velocity, frozen, inside_box, pose_change, se3_update,
                                    surface_loss, surface_points, track_view)

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SIZE = (60, 80)
SAMPLING = Sampling(stratified=16, surface=8, coarse=32)


def offset(translation, degrees_about_y) -> torch.Tensor:
    T = torch.eye(4)
    T[:3, 3] = torch.tensor(translation)
    T[:3, :3] = So3.exp(torch.tensor([[0.0, math.radians(degrees_about_y), 0.0]])).matrix()[0]
    return T


@pytest.fixture(scope="module")
def field_and_views(synthetic):
    frames = synthetic.select_scenes(["scene0001_00"])
    source = GroundTruthLabels()
    views = []
    for i in range(0, 16):
        f = frames[i]
        p = source(f)
        views.append(resized_view(FieldView(f.rgb, f.depth[0], p.probs, p.labelled, f.intrinsics.K,
                                            f.T_wc.float(), truth=f.label), *SIZE))
    lo, hi = bounds_from_views([v.depth for v in views], [v.K for v in views], [v.T_wc for v in views], 0.3)
    torch.manual_seed(0)
    field = SemanticField(lo, hi, 21, geo_resolutions=(0.24, 0.06), app_resolutions=(0.24, 0.06), channels=8)
    optimizer = make_optimizer(field, 0.01, 0.001)
    fit_views(field, views, 150, optimizer, SAMPLING, LossWeights(), 8, 8, torch.Generator().manual_seed(0))
    return field.eval(), views


@pytest.mark.parametrize("frame,optimizer", [(3, "adam"), (10, "adam"), (3, "gauss_newton"), (10, "gauss_newton")])
def test_a_planted_offset_is_recovered(field_and_views, frame, optimizer):
    field, views = field_and_views
    view = views[frame]
    guess = view.T_wc @ offset([0.03, -0.02, 0.01], 2.0)
    before_m, before_deg = pose_change(guess, view.T_wc)
    settings = TrackingSettings(optimizer=optimizer, iterations=60 if optimizer == "adam" else 10, pixels=1500,
                                lr_translation=0.01, lr_rotation=0.005)
    result = track_view(field, view, guess, settings, LossWeights(), SAMPLING, torch.Generator().manual_seed(1))
    after_m, after_deg = pose_change(result.T_wc, view.T_wc)
    assert not result.failed, result.reason
    assert not result.T_wc.requires_grad  # a pose with a graph breaks every later mapping step that reads it
    assert result.loss_tracked < 0.8 * result.loss_guess
    assert before_m > 0.035 and before_deg > 1.9
    assert after_m < 0.4 * before_m and after_m < 0.015, (before_m, after_m)
    assert after_deg < 0.5 * before_deg, (before_deg, after_deg)


@pytest.mark.parametrize("frame", [3, 10])
def test_a_planted_offset_is_recovered_with_the_last_frame_as_reference(field_and_views, frame):
    """frame_rgb at the default weight (FRAME_RGB), on the fitted field with the frame before, at its true pose, as a
    second colour reference: the offset is still recovered. At 80x60 a pixel is 2-3 cm of the wall and the frames are 3 cm
    and up to 9 degrees apart, so the term is coarse here and leaves the pose a few millimetres further off than
    the field alone; at the loop's 160x120 it lowers the ATE (README)."""
    from semmap.neural.photometric import ReferenceFrame
    from semmap.neural.tracking import FRAME_RGB

    field, views = field_and_views
    view, last = views[frame], views[frame - 1]
    guess = view.T_wc @ offset([0.03, -0.02, 0.01], 2.0)
    before_m, before_deg = pose_change(guess, view.T_wc)
    settings = TrackingSettings(optimizer="gauss_newton", iterations=10, pixels=1500, frame_rgb=FRAME_RGB)
    reference = ReferenceFrame(last.rgb, last.depth, last.K, last.T_wc)
    result = track_view(field, view, guess, settings, LossWeights(), SAMPLING, torch.Generator().manual_seed(1),
                        reference)
    after_m, after_deg = pose_change(result.T_wc, view.T_wc)
    assert not result.failed, result.reason
    assert after_m < 0.35 * before_m, (before_m, after_m)  # 3.7 cm -> 0.75-0.99 cm (frame 10, the field alone: 0.5)
    assert after_deg < 0.2 * before_deg, (before_deg, after_deg)  # 2 degrees -> 0.19-0.22


def test_the_gauss_newton_gradient_is_the_surface_losss_gradient_in_the_pose(field_and_views):
    """g of the reweighted system is the gradient of surface_loss in the pose update (central differences of the
    field against autograd through it), so the solver's signs and frames are those of the loss it reports."""
    field, views = field_and_views
    view = views[4]
    weights = LossWeights(rgb=0.3, sem=0.2, depth=1.0)
    obs = surface_points(view, 1500, torch.Generator().manual_seed(3))
    T = view.T_wc @ offset([0.01, 0.005, -0.01], 1.0)
    xi = torch.zeros(6, requires_grad=True)
    with frozen(field):
        surface_loss(field, obs, se3_update(T, xi[:3], xi[3:]), weights).backward()
    system = linearise(field, obs, T, weights, step=0.002, delta=1e-6)  # delta -> 0: surface_loss itself
    assert system.cost == pytest.approx(float(surface_loss(field, obs, T, weights)), rel=1e-4)
    cosine = torch.nn.functional.cosine_similarity(system.g.float(), xi.grad, dim=0)
    assert cosine > 0.98, (system.g, xi.grad)
    assert float(system.g.norm()) == pytest.approx(float(xi.grad.norm()), rel=0.15)
    assert torch.linalg.eigvalsh(system.H).min() >= -1e-9  # a Gauss-Newton system is positive semi-definite


def test_the_paper_mode_rendered_losses_also_move_the_pose_towards_the_truth(field_and_views):
    field, views = field_and_views
    view = views[6]
    guess = view.T_wc @ offset([0.03, -0.02, 0.0], 0.0)
    settings = TrackingSettings(mode="render", iterations=20, patches=4, lr_translation=0.005, lr_rotation=0.002)
    result = track_view(field, view, guess, settings, LossWeights(), SAMPLING, torch.Generator().manual_seed(2))
    assert pose_change(result.T_wc, view.T_wc)[0] < 0.8 * pose_change(guess, view.T_wc)[0]


def test_a_guess_far_off_fails_and_keeps_the_guess(field_and_views):
    field, views = field_and_views
    view = views[5]
    guess = view.T_wc @ offset([0.6, 0.4, -0.3], 40.0)
    settings = TrackingSettings(iterations=10, pixels=500, max_translation=0.02, max_rotation_deg=1.0,
                                lr_translation=0.05, lr_rotation=0.05)
    result = track_view(field, view, guess, settings, LossWeights(), SAMPLING, torch.Generator().manual_seed(3))
    assert result.failed and result.reason
    assert torch.equal(result.T_wc, guess.to(torch.float32))


def test_the_frozen_field_is_left_unchanged(field_and_views):
    field, views = field_and_views
    before = {k: v.clone() for k, v in field.state_dict().items()}
    track_view(field, views[2], views[2].T_wc @ offset([0.01, 0.0, 0.0], 0.5), TrackingSettings(iterations=3),
               LossWeights(), SAMPLING, torch.Generator().manual_seed(4))
    assert all(torch.equal(before[k], v) for k, v in field.state_dict().items())
    assert all(p.requires_grad for p in field.parameters())


def test_pose_algebra():
    T = offset([0.5, -1.0, 2.0], 30.0)
    step = offset([0.02, 0.01, -0.03], 3.0)
    # a constant motion is predicted exactly
    assert torch.allclose(constant_velocity(T, T @ step), T @ step @ step, atol=1e-6)
    # ... also as the mean over several frames, and applied to another last pose
    assert torch.allclose(constant_velocity(T, T @ step @ step @ step, 3), T @ step @ step @ step @ step, atol=1e-5)
    other = offset([1.0, 0.0, 0.0], -10.0)
    assert torch.allclose(constant_velocity(T, T @ step @ step, 2, other), other @ step, atol=1e-5)
    assert torch.equal(constant_velocity(None, T), T)
    # rho moves the camera along its own axes; phi turns it about its own axes
    moved = se3_update(T, torch.tensor([0.1, 0.0, 0.0]), torch.zeros(3))
    assert torch.allclose(moved[:3, 3], T[:3, 3] + 0.1 * T[:3, 0], atol=1e-6)
    turned = se3_update(T, torch.zeros(3), torch.tensor([0.0, math.radians(10.0), 0.0]))
    assert torch.allclose(invert(T) @ turned, offset([0, 0, 0], 10.0), atol=1e-6)
    metres, degrees = pose_change(T, T @ offset([0.03, 0.04, 0.0], 5.0))
    assert metres == pytest.approx(0.05, abs=1e-6) and degrees == pytest.approx(5.0, abs=1e-4)


def test_the_guess_averages_the_motion_over_the_velocity_window():
    step = offset([0.03, 0.0, 0.01], 2.0)
    truth = [offset([0.5, -1.0, 2.0], 30.0)]
    for _ in range(7):
        truth.append(truth[-1] @ step)
    tracked = [T.clone() for T in truth[:6]]
    tracked[5][:3, 3] += torch.tensor([0.01, 0.0, 0.0])  # the last frame tracked 1 cm off
    errors = {}
    for window in (1, 4):
        slam = OnlineSLAM(SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 3, channels=2), Sampling(), LossWeights(),
                          MappingSettings(), TrackingSettings(velocity_window=window))
        slam.records = [FrameRecord(i, f"f{i}", T) for i, T in enumerate(tracked)]
        errors[window] = pose_change(slam.guess(), truth[6])[0]
    # one step carries the 1 cm twice (the pose and the velocity); the mean over 4 steps adds a quarter of it
    assert errors[1] == pytest.approx(0.02, abs=2e-3)
    assert errors[4] == pytest.approx(0.0125, abs=2e-3)
    # a failed frame is skipped: its guess stays, the velocity comes from the good ones around it
    slam.records = [FrameRecord(i, f"f{i}", T.clone()) for i, T in enumerate(truth[:6])]
    slam.records[4].failed = True
    slam.records[4].T_wc = offset([9.0, 9.0, 9.0], 0.0)
    assert pose_change(slam.guess(), truth[6])[0] < 1e-4


def test_a_loss_over_the_recent_median_fails_and_the_reference_follows_the_view(monkeypatch):
    """The tracked loss doubles at frame 4 (the view turns onto unmapped space) and stays: frames 4-7 fail as over
    1.5x the median of the last ten tracked frames, then that median, failed frames included, has risen with the
    view and frame 8 on are kept (a reference of good frames alone would fail every later frame)."""
    import semmap.neural.online as online_module
    from semmap.neural.tracking import TrackResult

    losses = iter([1.0] * 3 + [2.0] * 8)

    def fake_track(field, view, T_guess, *args):
        return TrackResult(T_guess.clone(), False, "", 3.0, next(losses), 0.0, 0.0)

    monkeypatch.setattr(online_module, "track_view", fake_track)
    slam = OnlineSLAM(SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 3, channels=2), Sampling(), LossWeights(),
                      MappingSettings(first_iterations=0, iterations=0), TrackingSettings(max_loss_growth=1.5))
    view = FieldView(torch.rand(3, 8, 8), torch.ones(8, 8), torch.full((3, 8, 8), 1 / 3), torch.ones(8, 8, dtype=bool),
                     torch.tensor([[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]]), torch.eye(4))
    slam.step(view, torch.eye(4))
    records = [slam.step(view) for _ in range(11)]
    assert [r.failed for r in records] == [False] * 3 + [True] * 4 + [False] * 4
    assert "the map is lost" in records[3].reason


def test_without_a_growth_limit_a_rising_loss_fails_no_frame(monkeypatch):
    """max_loss_growth None (the default): the same doubled loss fails no frame, and every frame is tracked."""
    import semmap.neural.online as online_module
    from semmap.neural.tracking import TrackResult

    losses = iter([1.0] * 3 + [2.0] * 8)

    def fake_track(field, view, T_guess, *args):
        return TrackResult(T_guess.clone(), False, "", 3.0, next(losses), 0.0, 0.0)

    monkeypatch.setattr(online_module, "track_view", fake_track)
    slam = OnlineSLAM(SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 3, channels=2), Sampling(), LossWeights(),
                      MappingSettings(first_iterations=0, iterations=0), TrackingSettings())
    view = FieldView(torch.rand(3, 8, 8), torch.ones(8, 8), torch.full((3, 8, 8), 1 / 3), torch.ones(8, 8, dtype=bool),
                     torch.tensor([[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]]), torch.eye(4))
    slam.step(view, torch.eye(4))
    records = [slam.step(view) for _ in range(11)]
    assert TrackingSettings().max_loss_growth is None
    assert not any(r.failed for r in records) and all(r.tracked for r in records)


def test_points_outside_the_box_are_left_out_and_a_view_beyond_it_fails(field_and_views):
    field, views = field_and_views
    view = views[4]
    obs = surface_points(view, 400, torch.Generator().manual_seed(0))
    assert inside_box(obs, view.T_wc, field.lo, field.hi).points.shape[0] == 400
    shifted = view.T_wc.clone()
    shifted[:3, 3] = field.hi + 2.0  # the camera outside the box, its points further out
    assert inside_box(obs, shifted, field.lo, field.hi).points.shape[0] == 0
    result = track_view(field, view, shifted, TrackingSettings(iterations=3), LossWeights(), SAMPLING,
                        torch.Generator().manual_seed(5))
    assert result.failed and "box" in result.reason
    assert torch.equal(result.T_wc, shifted)


def test_keyframe_windows():
    frames = list(range(10))
    generator = torch.Generator().manual_seed(0)
    assert select_window(frames, 4, "recent", generator) == [6, 7, 8, 9]
    drawn = select_window(frames, 4, "random", generator)
    assert len(drawn) == 4 and len(set(drawn)) == 4 and drawn == sorted(drawn)
    assert select_window(frames[:2], 4, "random", generator) == [0, 1]
    assert select_window(frames, 0, "recent", generator) == []
    with pytest.raises(ValueError, match="recent, random"):
        select_window(frames, 2, "nearest", generator)


class PlaneField(torch.nn.Module):
    """An analytic field: the plane z = 1 (signed distance z - 1), its colour a ramp along x, no classes."""

    truncation = 0.06

    def forward(self, points):
        ramp = (0.5 + 0.3 * torch.sin(4.0 * points[:, 0]))[:, None].expand(-1, 3)
        return {"sdf": points[:, 2] - 1.0, "rgb": ramp, "sem": torch.zeros(points.shape[0], 2)}


def plane_observation(T_true):
    from semmap.neural.tracking import SurfacePoints

    u, v = torch.meshgrid(torch.linspace(-0.5, 0.5, 30), torch.linspace(-0.4, 0.4, 24), indexing="ij")
    depth = 1.0 - float(T_true[2, 3])
    points = torch.stack([u.reshape(-1) * depth, v.reshape(-1) * depth, torch.full((u.numel(),), depth)], dim=1)
    world = points @ T_true[:3, :3].T + T_true[:3, 3]
    rgb = PlaneField()(world)["rgb"]
    n = points.shape[0]
    return SurfacePoints(points, rgb, torch.zeros(n, dtype=torch.int64), torch.zeros(n, dtype=torch.bool))


def test_gauss_newton_on_a_plane_recovers_what_the_view_constrains_and_keeps_the_rest():
    """The plane fixes depth and, through its colour ramp, x; nothing fixes y: the solver recovers x and z to a
    fifth of a millimetre and leaves y where the guess put it (Adam's steps of the rate's size would not). A motion
    prior of 10 cm holds x, which only the weak colour term constrains, and still lets depth pull z in."""
    from semmap.neural.gauss_newton import prior_precision, track_gauss_newton

    T_true = torch.eye(4)
    T_true[:3, 3] = torch.tensor([0.1, -0.05, 0.2])
    obs = plane_observation(T_true)
    guess = T_true @ offset([0.02, 0.01, 0.015], 0.0)
    weights = LossWeights(rgb=0.3, sem=0.0, depth=1.0)
    T, accepted = track_gauss_newton(PlaneField(), obs, guess, weights, 12, step=0.005)
    error = (invert(T_true) @ T)[:3, 3]
    assert accepted >= 2
    assert abs(float(error[0])) < 2e-4 and abs(float(error[2])) < 2e-4, error
    assert abs(float(error[1]) - 0.01) < 1e-4, error
    T, _ = track_gauss_newton(PlaneField(), obs, guess, weights, 12, step=0.005, precision=prior_precision(0.1, 5.0))
    error = (invert(T_true) @ T)[:3, 3]
    assert float(error[0]) > 0.018 and abs(float(error[1]) - 0.01) < 1e-4, error
    assert abs(float(error[2])) < 1e-3, error


def test_the_motion_prior_is_a_gaussian_on_the_pose_around_the_guess():
    from semmap.neural.gauss_newton import Linearised, prior_precision, with_prior

    precision = prior_precision(0.05, 2.0)
    assert precision[:3].tolist() == pytest.approx([400.0] * 3)
    assert precision[3:].tolist() == pytest.approx([1 / math.radians(2.0) ** 2] * 3)
    assert prior_precision(0.0, 0.0) is None  # no prior
    empty = Linearised(0.0, torch.zeros(6, 6, dtype=torch.float64), torch.zeros(6, dtype=torch.float64))
    guess = offset([0.3, 0.1, -0.2], 20.0)
    at_guess = with_prior(empty, guess, guess, precision)
    assert at_guess.cost == pytest.approx(0.0, abs=1e-12) and at_guess.g.abs().max() < 1e-9
    assert torch.allclose(at_guess.H, torch.diag(precision))
    moved = with_prior(empty, guess @ offset([0.02, 0.0, 0.0], 0.0), guess, precision)
    assert moved.cost == pytest.approx(0.5 * 400.0 * 0.02 ** 2, rel=1e-6)
    assert moved.g.tolist() == pytest.approx([400.0 * 0.02, 0, 0, 0, 0, 0], abs=1e-5)  # float32 poses


def test_a_given_motion_moves_the_last_pose_into_the_guess(monkeypatch):
    """mapper.tracking.guess=orb: the tracker starts from the last pose moved by the motion the caller gives, and a
    frame without one falls back to the constant-velocity guess; a frame that fails keeps the guess it was given."""
    import semmap.neural.online as online_module
    from semmap.neural.tracking import TrackResult

    guesses = []

    def fake_track(field, view, T_guess, *args):
        guesses.append(T_guess.clone())
        return TrackResult(T_guess.clone(), len(guesses) == 3, "planted", 1.0, 1.0, 0.0, 0.0)

    monkeypatch.setattr(online_module, "track_view", fake_track)
    slam = OnlineSLAM(SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 3, channels=2), Sampling(), LossWeights(),
                      MappingSettings(first_iterations=0, iterations=0), TrackingSettings(guess="orb"))
    view = FieldView(torch.rand(3, 8, 8), torch.ones(8, 8), torch.full((3, 8, 8), 1 / 3), torch.ones(8, 8, dtype=bool),
                     torch.tensor([[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]]), torch.eye(4))
    T0, motion = offset([0.5, -1.0, 2.0], 30.0), offset([0.02, 0.0, -0.01], 8.0)
    slam.step(view, T0)
    first = slam.step(view, motion=motion)
    assert torch.allclose(guesses[0], T0 @ motion, atol=1e-6) and torch.allclose(first.T_wc, T0 @ motion, atol=1e-6)
    slam.step(view)  # no motion: the constant-velocity guess carries the last step on
    assert torch.allclose(guesses[1], T0 @ motion @ motion, atol=1e-5)
    failed = slam.step(view, motion=motion)
    assert failed.failed and torch.allclose(failed.T_wc, guesses[2], atol=1e-6)
    with pytest.raises(ValueError, match="tracking guess"):
        TrackingSettings(guess="imu")


def test_a_loss_over_the_limit_is_kept_where_the_motion_tracker_agrees(monkeypatch):
    """guess=orb: the tracked loss doubles at frame 4 (the view meets thinly mapped space); where the tracked pose
    stays within agree_translation / agree_rotation_deg of the guess the frame is kept, and where it moved further
    the map is lost as before."""
    import semmap.neural.online as online_module
    from semmap.neural.tracking import TrackResult

    losses = iter([1.0] * 3 + [2.0] * 2)
    nudges = iter([0.0] * 4 + [0.05])  # metres the tracker moves the pose from its guess

    def fake_track(field, view, T_guess, *args):
        T = T_guess.clone()
        T[0, 3] += next(nudges)
        return TrackResult(T, False, "", 3.0, next(losses), 0.0, 0.0)

    monkeypatch.setattr(online_module, "track_view", fake_track)
    slam = OnlineSLAM(SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 3, channels=2), Sampling(), LossWeights(),
                      MappingSettings(first_iterations=0, iterations=0),
                      TrackingSettings(guess="orb", max_loss_growth=1.5, agree_translation=0.02,
                                       agree_rotation_deg=1.0))
    view = FieldView(torch.rand(3, 8, 8), torch.ones(8, 8), torch.full((3, 8, 8), 1 / 3), torch.ones(8, 8, dtype=bool),
                     torch.tensor([[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]]), torch.eye(4))
    slam.step(view, torch.eye(4))
    motion = offset([0.01, 0.0, 0.0], 1.0)
    records = [slam.step(view, motion=motion) for _ in range(5)]
    assert [r.failed for r in records] == [False] * 4 + [True]
    assert "the map is lost" in records[4].reason


def test_frames_tracked_by_gauss_newton_are_mapped_over_several_iterations(field_and_views):
    """A tracked pose enters the keyframe window; each mapping iteration must be able to read it again."""
    import copy

    field, views = field_and_views
    slam = OnlineSLAM(copy.deepcopy(field).train(), SAMPLING, LossWeights(),
                      MappingSettings(first_iterations=2, iterations=3, every=1, window=3, keyframe_every=1, patches=2),
                      TrackingSettings(optimizer="gauss_newton", iterations=4, pixels=400))
    for k in range(4):
        record = slam.step(views[k], views[0].T_wc if k == 0 else None)
        assert record.mapped and not record.T_wc.requires_grad, (k, record.reason)
        assert math.isfinite(record.map_loss)
    assert sum(r.tracked and not r.failed for r in slam.records) >= 2
    assert pose_change(slam.records[-1].T_wc, views[3].T_wc)[0] < 0.02


def test_the_orb_guess_brings_its_motion_prior_unless_one_is_given():
    orb = TrackingSettings(guess="orb", prior_translation=None, prior_rotation_deg=None)
    assert (orb.prior_translation, orb.prior_rotation_deg) == (0.01, 0.5)
    velocity = TrackingSettings(guess="constant_velocity", prior_translation=None, prior_rotation_deg=None)
    assert (velocity.prior_translation, velocity.prior_rotation_deg) == (0.0, 0.0)
    given = TrackingSettings(guess="orb", prior_translation=0.0, prior_rotation_deg=2.0)
    assert (given.prior_translation, given.prior_rotation_deg) == (0.0, 2.0)


def test_the_gauss_newton_tracker_brings_the_last_frames_colour_unless_told():
    assert TrackingSettings(optimizer="gauss_newton", frame_rgb=None).frame_rgb == 30.0
    assert TrackingSettings(optimizer="adam", frame_rgb=None).frame_rgb == 0.0  # Adam has no such term
    assert TrackingSettings(optimizer="gauss_newton", frame_rgb=0.5).frame_rgb == 0.5
    with pytest.raises(ValueError, match="needs optimizer 'gauss_newton'"):
        TrackingSettings(optimizer="adam", frame_rgb=1.0)


@pytest.mark.parametrize("joint", [True, False])
def test_joint_mapping_moves_a_planted_pose_error_towards_the_truth(field_and_views, joint):
    """mapping.joint_poses: mapping a window whose newest pose is planted 2 cm / 1 degree off the truth moves that
    pose back towards it (the field was fitted at the true poses) and writes it to its record; the first frame's
    pose fixes the map's frame and stays as it was. Without it the poses are left alone."""
    import copy

    field, views = field_and_views
    settings = MappingSettings(patches=8, joint_poses=joint, pose_lr=0.002)
    slam = OnlineSLAM(copy.deepcopy(field).train(), SAMPLING, LossWeights(), settings,
                      TrackingSettings(optimizer="gauss_newton"), seed=2)
    frames = [0, 4, 8]
    planted = views[8].T_wc @ offset([0.015, -0.01, 0.01], 1.0)
    window = [views[0], views[4], replace(views[8], T_wc=planted)]
    slam.records = [FrameRecord(i, views[i].name, (planted if i == 8 else views[i].T_wc).clone()) for i in range(9)]
    slam.map(window, 40, "test", 8, frames)
    before_m, before_deg = pose_change(planted, views[8].T_wc)
    after_m, after_deg = pose_change(slam.records[8].T_wc, views[8].T_wc)
    assert torch.equal(slam.records[0].T_wc, views[0].T_wc)
    assert not slam.records[8].T_wc.requires_grad
    if joint:
        assert after_m < 0.6 * before_m, (before_m, after_m)
        assert after_deg < 0.8 * before_deg, (before_deg, after_deg)
        assert pose_change(slam.records[4].T_wc, views[4].T_wc)[0] < 0.01  # a good pose stays good
    else:
        assert torch.equal(slam.records[8].T_wc, planted) and torch.equal(slam.records[4].T_wc, views[4].T_wc)



def textured(world):
    """A plane's colour with detail along both x and y, sharper than any CPU field holds."""
    shade = 0.5 + 0.2 * torch.sin(9.0 * world[:, 0]) + 0.2 * torch.cos(11.0 * world[:, 1])
    return shade[:, None].expand(-1, 3).contiguous()


def plane_frame(T_wc, width=80, height=60, focal=70.0):
    """The plane z = 1 seen from T_wc (4,4, a pure translation): rgb (3,H,W), depth (H,W), K (3,3)."""
    K = torch.tensor([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1.0]])
    v, u = torch.meshgrid(torch.arange(height, dtype=torch.float32), torch.arange(width, dtype=torch.float32),
                          indexing="ij")
    z = torch.full_like(u, 1.0 - float(T_wc[2, 3]))
    camera = torch.stack([(u - K[0, 2]) / focal * z, (v - K[1, 2]) / focal * z, z], dim=-1).reshape(-1, 3)
    rgb = textured(camera + T_wc[:3, 3]).T.reshape(3, height, width)
    return rgb, z, K


def test_the_last_frames_colour_fixes_what_the_fields_depth_leaves_free():
    """The field knows only the plane's depth (no colour term): it fixes z and the tilts, and x, y and the roll
    stay where the guess put them. The last frame's sharp image of the textured plane (frame_rgb) fixes them too,
    to a millimetre; a point the last frame does not see, or sees hidden, gives no colour."""
    from semmap.neural.gauss_newton import track_gauss_newton
    from semmap.neural.photometric import ReferenceFrame
    from semmap.neural.tracking import SurfacePoints

    T_true, T_last = torch.eye(4), torch.eye(4)
    T_true[:3, 3] = torch.tensor([0.1, -0.05, 0.2])
    T_last[:3, 3] = torch.tensor([0.08, -0.04, 0.19])
    rgb, depth, K = plane_frame(T_true)
    pick = torch.arange(0, depth.numel(), 7)
    v, u = pick // depth.shape[1], pick % depth.shape[1]
    z = depth[v, u]
    points = torch.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], dim=1)
    n = points.shape[0]
    obs = SurfacePoints(points, rgb[:, v, u].T, torch.zeros(n, dtype=torch.int64), torch.zeros(n, dtype=torch.bool))
    reference = ReferenceFrame(*plane_frame(T_last), T_last)
    guess = T_true @ offset([0.012, -0.01, 0.008], 0.0)
    weights = LossWeights(rgb=0.0, sem=0.0, depth=1.0)
    T, _ = track_gauss_newton(PlaneField(), obs, guess, weights, 12, step=0.005)
    free = (invert(T_true) @ T)[:3, 3]
    assert abs(float(free[2])) < 5e-4 and abs(float(free[0]) - 0.012) < 1e-4 and abs(float(free[1]) + 0.01) < 1e-4
    T, _ = track_gauss_newton(PlaneField(), obs, guess, weights, 12, step=0.005, reference=reference,
                              reference_weight=1.0)
    fixed = invert(T_true) @ T
    assert fixed[:3, 3].abs().max() < 1e-3, fixed
    assert pose_change(T, T_true)[1] < 0.05

    world = torch.tensor([[0.1, -0.05, 1.0], [0.1, -0.05, 0.9], [3.0, 0.0, 1.0], [0.1, -0.05, 0.1]])
    colour, seen = reference.sample(world)
    assert seen.tolist() == [True, False, False, False]  # on the plane; 10 cm off it; outside the image; behind
    assert torch.allclose(colour[0], textured(world[:1])[0], atol=0.02)


@pytest.mark.parametrize("frame_rgb", [0.0, 1.0])
def test_the_reference_is_the_last_frame_that_did_not_fail_at_its_pose(monkeypatch, frame_rgb):
    """frame_rgb > 0: each frame is tracked against the last good frame's own image at that frame's pose (a failed
    frame's image is not one: its pose is only the guess); 0: no reference is built into the tracking."""
    import semmap.neural.online as online_module
    from semmap.neural.tracking import TrackResult

    given = []

    def fake_track(field, view, T_guess, settings, weights, sampling, generator, reference):
        given.append(reference)
        T = T_guess.clone()
        T[0, 3] += 0.01 * len(given)
        return TrackResult(T, len(given) == 2, "planted", 1.0, 1.0, 0.0, 0.0)

    monkeypatch.setattr(online_module, "track_view", fake_track)
    slam = OnlineSLAM(SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 3, channels=2), Sampling(), LossWeights(),
                      MappingSettings(first_iterations=0, iterations=0),
                      TrackingSettings(optimizer="gauss_newton", frame_rgb=frame_rgb))
    K = torch.tensor([[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]])
    views = [FieldView(torch.full((3, 8, 8), i / 4), torch.ones(8, 8), torch.full((3, 8, 8), 1 / 3),
                       torch.ones(8, 8, dtype=bool), K, torch.eye(4)) for i in range(4)]
    records = [slam.step(views[0], offset([0.3, 0.0, 0.0], 5.0))] + [slam.step(v) for v in views[1:]]
    assert [r.failed for r in records] == [False, False, True, False]
    if frame_rgb == 0:
        assert given == [None] * 3
        return
    # frame 1 is tracked against frame 0, frame 2 against frame 1, and frame 3 (after frame 2 failed) against frame 1
    for reference, source in zip(given, (0, 1, 1)):
        assert torch.equal(reference.rgb, views[source].rgb) and torch.equal(reference.T_wc, records[source].T_wc)
