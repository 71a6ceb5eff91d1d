"""The last frame as a colour reference, on real 7-Scenes frames: a frame's surface points, moved by the true
poses into the frame before, meet the colour they had there; a pose 2 cm off does not."""

import torch

from semmap.neural.batch import FieldView
from semmap.neural.evaluate import resized_view
from semmap.neural.photometric import ReferenceFrame
from semmap.neural.tracking import surface_points


def small_view(frame) -> FieldView:
    """A 7-Scenes frame at 160x120, as the online loop fits it."""
    H, W = frame.depth.shape[-2:]
    probs = torch.full((21, H, W), 1 / 21)
    view = FieldView(frame.rgb, frame.depth[0], probs, torch.zeros(H, W, dtype=torch.bool), frame.intrinsics.K,
                     frame.T_wc.float())
    return resized_view(view, 120, 160)


def colour_error(reference: ReferenceFrame, view: FieldView, T_wc: torch.Tensor, points) -> tuple[float, float]:
    """Median |colour error| of the points it sees, and the share it sees."""
    world = points.points @ T_wc[:3, :3].T + T_wc[:3, 3]
    colour, seen = reference.sample(world)
    return float((colour - points.rgb)[seen].abs().mean(dim=1).median()), float(seen.float().mean())


def test_real_frames_meet_their_colour_in_the_frame_before(seven_scenes):
    for i in (0, 10, 30):
        before, after = small_view(seven_scenes[i]), small_view(seven_scenes[i + 1])
        reference = ReferenceFrame(before.rgb, before.depth, before.K, before.T_wc)
        points = surface_points(after, 2000, torch.Generator().manual_seed(i))
        at_truth, seen = colour_error(reference, after, after.T_wc, points)
        shifted = after.T_wc.clone()
        shifted[:3, 3] += torch.tensor([0.02, 0.0, 0.0])
        off, _ = colour_error(reference, after, shifted, points)
        assert seen > 0.9, (i, seen)  # consecutive frames overlap almost wholly
        assert at_truth < 0.015, (i, at_truth)  # colour units in [0, 1]: about 0.01
        assert off > 1.5 * at_truth, (i, at_truth, off)
