"""The density model r^2 c^2 / s against the single-view map's point counts over whole scenes: a synthetic room at
the depth camera's 480x640 and the real 7-Scenes frames (whose depth has holes, more of them at the borders)."""

from __future__ import annotations

import pytest

from semmap.tracking.gt import GroundTruthPoses
from semmap.tuning.density import density, fit_density
from semmap.tuning.measure import SceneRun, density_run
from semmap.tuning.space import Setting

# (r, c, s) across the space; the skips divide the scenes' keyframe counts (18 and 50), so the frame counts are the
# model's K / s exactly and what is left is the grids' rounding and which pixels have depth
SETTINGS = [Setting(0.0, 1.0, 1.0, 1), Setting(0.0, 0.7, 0.9, 2), Setting(0.0, 0.95, 0.55, 1),
            Setting(0.0, 0.5, 0.99, 2), Setting(0.0, 0.8, 0.8, 2), Setting(0.0, 0.6, 0.85, 1)]


def fitted(frames, keyframe_every: int, settings=SETTINGS) -> tuple[dict, list[dict]]:
    run = SceneRun(frames, GroundTruthPoses().run(frames), keyframe_every, 0.5, 30.0, 0.1, 10.0)
    runs = [density_run(run, s) for s in settings]
    return fit_density([density(s.r, s.c, s.s) for s in settings], [r["points"] for r in runs]), runs


@pytest.mark.slow
def test_density_model_matches_a_synthetic_rooms_point_counts(synthetic, one_torch_thread):
    frames = synthetic.select_scenes([synthetic.scenes[3]])
    fit, runs = fitted(frames, 2)
    assert [r["inference_frames"] for r in runs] == [18 // s.s for s in SETTINGS]
    assert fit["max_rel_error"] < 0.05 and fit["mean_rel_error"] < 0.02, fit
    assert fit["points_per_unit"] == pytest.approx(runs[0]["points"], rel=0.02)  # r = c = s = 1: every pixel


@pytest.mark.slow
def test_density_model_on_real_frames_is_within_a_few_percent(seven_scenes, one_torch_thread):
    frames = seven_scenes.select_scenes(seven_scenes.scenes)
    fit, runs = fitted(frames, 1)
    assert fit["max_rel_error"] < 0.06 and fit["mean_rel_error"] < 0.03, fit
    # the worst setting is the narrow crop: the centre of a real depth image has fewer holes than its borders,
    # so a crop keeps more points than its area says and the model undercounts it
    worst = max(range(len(SETTINGS)), key=lambda k: abs(fit["rel_errors"][k]))
    assert SETTINGS[worst].c == 0.55 and fit["rel_errors"][worst] < 0


def test_the_tuners_samples_are_scored_in_the_datas_class_set(tmp_path, synthetic, one_torch_thread):
    """classes=nyu40: the tuner's label sources give NYU's 41 classes and its samples score the single-view map in
    them; a checkpoint of ScanNet's 20 has no mapping to NYU's 40 and is refused in one line."""
    from conftest import TEST_SCENES
    from helpers import compose_cfg
    from semmap.class_sets import NYU40
    from semmap.data.synthetic import SyntheticScenes
    from semmap.errors import ConfigError
    from semmap.models.builders import mobilenet_rgbd
    from semmap.models.checkpoint import save_segmenter
    from semmap.tasks.tune import source_factory
    from semmap.tuning.measure import accuracy_sample

    data = SyntheticScenes(num_scenes=TEST_SCENES, scenes=[synthetic.scenes[3]], image_size=(60, 80),
                           classes="nyu40", progress=False)
    frames = [data[0], data[9]]
    assert max(int(f.label.max()) for f in frames) > 20  # NYU ids
    nyu = save_segmenter(mobilenet_rgbd(width_mult=0.25, num_classes=41), tmp_path / "nyu.ckpt", max_depth=10.0,
                         classes=NYU40.record())
    make = source_factory(compose_cfg("evaluate", ["task=tune", "classes=nyu40"], tmp_path))
    source = make(str(nyu), 0)
    assert source.classes.name == "nyu40" and source(frames[0]).probs.shape[0] == 41
    sample = accuracy_sample(0, Setting(0.25, 0.8, 0.9, 1, 0), frames, source, 0.1, 10.0)
    assert 0.0 <= sample.overall_acc <= 1.0 and sample.points > 0
    scannet = save_segmenter(mobilenet_rgbd(width_mult=0.25), tmp_path / "scannet.ckpt", max_depth=10.0)
    with pytest.raises(ConfigError, match="predicts the scannet20 classes but the data is labelled in nyu40"):
        make(str(scannet), 0)
