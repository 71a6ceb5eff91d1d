"""The online run's frame-by-frame figure: drawn with or without reference poses, refused on ragged arrays."""

import numpy as np
import pytest
from PIL import Image

from semmap.evaluation.online_plot import FrameTimeline, plot_online_timeline


def timeline(frames: int, error: np.ndarray | None = None) -> FrameTimeline:
    rng = np.random.default_rng(0)
    loss = rng.uniform(0.05, 0.1, frames)
    loss[0] = np.nan  # the first frame is given, not tracked
    flags = lambda every: np.arange(frames) % every == 0  # noqa: E731
    map_seconds = np.where(flags(3), 0.7, 0.0)
    map_seconds[0] = 20.0  # the first mapping is long
    return FrameTimeline(loss, flags(7), flags(3), flags(5), np.arange(frames) % 5 == 2,
                         np.full(frames, 0.3), map_seconds,
                         error if error is not None else rng.uniform(0, 0.03, frames))


@pytest.mark.parametrize("with_reference", [True, False])
def test_the_timeline_is_drawn(tmp_path, with_reference):
    path = plot_online_timeline(timeline(40, None if with_reference else np.full(40, np.nan)),
                                tmp_path / "figures" / "timeline.png", title="room")
    image = np.asarray(Image.open(path).convert("L"))
    assert image.shape[0] > 500 and image.shape[1] > 700
    assert image.std() > 10  # drawn, not blank


def test_ragged_arrays_are_refused():
    t = timeline(10)
    with pytest.raises(ValueError, match="differ in length"):
        FrameTimeline(t.loss, t.failed[:-1], t.mapped, t.keyframe, t.heldout, t.track_seconds, t.map_seconds, t.error)
