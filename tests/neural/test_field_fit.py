"""The Sem-SLAM field fitted with ground-truth poses on a small synthetic scene: every loss term falls and held-out
depth lands within 3 cm; the fused semantics beat the noisy labels it was given; every fusion mode trains."""

import pytest
import torch

from semmap.labels import GroundTruthLabels, NoisyGroundTruthLabels
from semmap.neural.batch import FieldView
from semmap.neural.bounds import bounds_from_views
from semmap.neural.evaluate import resized_view, score_views
from semmap.neural.field import SemanticField
from semmap.neural.losses import LossWeights
from semmap.neural.optimise import Sampling, fit_views, make_optimizer

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SIZE = (30, 40)
SMALL = dict(geo_resolutions=(0.32, 0.12), app_resolutions=(0.32, 0.08), channels=8, hidden=32)
SAMPLING = Sampling(stratified=16, surface=8, coarse=32)


def views_of(synthetic, source, scene="scene0001_00", every=2):
    frames = synthetic.select_scenes([scene])
    views = []
    for i in range(0, len(frames), every):
        f = frames[i]
        p = source(f)
        views.append(resized_view(FieldView(f.rgb, f.depth[0], p.probs, p.labelled, f.intrinsics.K, f.T_wc,
                                            truth=f.label), *SIZE))
    return views[::2], views[1::2]


def fitted(train, iterations, fusion="cross_self", seed=0):
    lo, hi = bounds_from_views([v.depth for v in train], [v.K for v in train], [v.T_wc for v in train])
    torch.manual_seed(seed)
    field = SemanticField(lo, hi, 21, fusion=fusion, **SMALL)
    optimizer = make_optimizer(field, 0.02, 0.002)
    generator = torch.Generator().manual_seed(seed)
    first = fit_views(field, train, 1, optimizer, SAMPLING, LossWeights(), 8, 8, generator)
    last = fit_views(field, train, iterations, optimizer, SAMPLING, LossWeights(), 8, 8, generator)
    return field, first, last


@pytest.fixture(scope="module")
def gt_views(synthetic):
    return views_of(synthetic, GroundTruthLabels())


def test_mapping_with_known_poses_lowers_every_loss_and_renders_depth(gt_views):
    train, held = gt_views
    field, first, last = fitted(train, 150)
    for term in ("rgb", "sem", "depth", "sdf", "total"):
        assert last[term] < first[term], (term, first, last)
    scores = score_views(field.eval(), held[:3], SAMPLING).metrics()
    assert scores["depth_l1"] < 0.03, scores
    assert scores["coverage"] > 0.9, scores


def test_fused_semantics_beat_salt_and_pepper_labels(synthetic):
    train, held = views_of(synthetic, NoisyGroundTruthLabels("salt_pepper", 0.3, seed=1))
    field, _, _ = fitted(train, 100)
    scores = score_views(field.eval(), held[:3], SAMPLING).metrics()
    # 30% of the labelled pixels carry a random class: the field, fed every view, outvotes them
    assert scores["miou"] > scores["input_miou"] + 0.2, scores


@pytest.mark.parametrize("fusion", ["concat", "cross"])
def test_other_fusions_train(gt_views, fusion):
    train, _ = gt_views
    _, first, last = fitted(train, 30, fusion=fusion)
    assert last["total"] < first["total"]
