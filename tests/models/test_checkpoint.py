"""Checkpoints: weights that are not finite are the checkpoint's fault; the loaded net remembers its file."""

import pytest
import torch
from torch import nn

from semmap.errors import DataError
from semmap.models import load_segmenter, mobilenet_rgbd, save_segmenter
from semmap.models.checkpoint import checkpoint_of, non_finite_tensors


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_a_checkpoint_with_non_finite_weights_is_refused(value, tmp_path):
    net = mobilenet_rgbd(width_mult=0.25)
    with torch.no_grad():
        net.head.classifier.weight[3, 7] = value
    path = save_segmenter(net, tmp_path / "diverged.ckpt", max_depth=10.0)
    n = len([*net.parameters(), *net.buffers()])
    with pytest.raises(DataError, match=rf"diverged.ckpt: holds NaN/inf weights \(1 of {n} tensors, e.g. "
                                        r"head.classifier.weight\)"):
        load_segmenter(path)


def test_non_finite_batch_norm_statistics_are_refused_too(tmp_path):
    net = mobilenet_rgbd(width_mult=0.25)
    bn = next(m for m in net.modules() if isinstance(m, nn.BatchNorm2d))
    bn.running_var[0] = float("nan")
    path = save_segmenter(net, tmp_path / "m.ckpt", max_depth=10.0)
    with pytest.raises(DataError, match=r"holds NaN/inf weights \(1 of .* e.g. backbone.features.0.1.running_var"):
        load_segmenter(path)


def test_integer_buffers_and_finite_weights_pass_and_the_net_knows_its_file(tmp_path):
    net = mobilenet_rgbd(width_mult=0.25)
    assert non_finite_tensors(net.named_buffers()) == []  # num_batches_tracked (int64) is not checked
    path = save_segmenter(net, tmp_path / "good.ckpt", max_depth=10.0)
    loaded, _ = load_segmenter(path)
    assert checkpoint_of(loaded) == str(path)
    assert checkpoint_of(mobilenet_rgbd(width_mult=0.25)) == "the segmenter"
    assert set(loaded.state_dict()) == set(net.state_dict())  # the remembered file is no state
