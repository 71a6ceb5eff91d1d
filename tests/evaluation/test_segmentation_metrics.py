"""Confusion-matrix metrics, checked against torchmetrics on random data and against hand-computed cases."""

import math

import pytest
import torch
from torchmetrics.classification import MulticlassAccuracy, MulticlassConfusionMatrix, MulticlassJaccardIndex

from semmap.evaluation.segmentation import by_class_name, confusion_matrix, metrics_from_confusion, summary_block


def random_labels(seed: int, n: int = 20000, drop_truth=(), drop_pred=()):
    g = torch.Generator().manual_seed(seed)
    target = torch.randint(0, 21, (n,), generator=g)  # includes unlabelled pixels (0)
    # predictions right ~40% of the time, never class 0
    pred = torch.where(torch.rand(n, generator=g) < 0.4, target, torch.randint(1, 21, (n,), generator=g))
    pred = torch.where(pred == 0, torch.randint(1, 21, (n,), generator=g), pred)
    for c in drop_truth:
        target[target == c] = 0
    for c in drop_pred:
        pred[pred == c] = c + 1
    return pred, target


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_metrics_equal_torchmetrics_on_random_data(seed):
    pred, target = random_labels(seed)
    cm = confusion_matrix(pred, target)
    m = metrics_from_confusion(cm)
    tm_cm = MulticlassConfusionMatrix(21, ignore_index=0)(pred, target)
    assert torch.equal(cm[1:], tm_cm[1:])
    assert m["overall_acc"] == pytest.approx(MulticlassAccuracy(21, average="micro", ignore_index=0)(pred, target).item(), abs=1e-6)
    assert m["mean_class_acc"] == pytest.approx(MulticlassAccuracy(21, average="macro", ignore_index=0)(pred, target).item(), abs=1e-6)
    assert m["miou"] == pytest.approx(MulticlassJaccardIndex(21, average="macro", ignore_index=0)(pred, target).item(), abs=1e-6)
    per_acc = MulticlassAccuracy(21, average="none", ignore_index=0)(pred, target)
    per_iou = MulticlassJaccardIndex(21, average="none", ignore_index=0)(pred, target)
    assert torch.allclose(m["class_acc"][1:].float(), per_acc[1:], atol=1e-6)
    assert torch.allclose(m["class_iou"][1:].float(), per_iou[1:], atol=1e-6)
    assert math.isnan(m["class_acc"][0]) and math.isnan(m["class_iou"][0])


def test_classes_absent_from_the_truth_are_left_out_of_the_mean_accuracy():
    pred, target = random_labels(3, drop_truth=(5, 9), drop_pred=(12,))
    m = metrics_from_confusion(confusion_matrix(pred, target))
    per_acc = MulticlassAccuracy(21, average="none", ignore_index=0)(pred, target)
    present = [c for c in range(1, 21) if c not in (5, 9)]
    assert torch.allclose(m["class_acc"][present].float(), per_acc[present], atol=1e-6)
    assert math.isnan(m["class_acc"][5]) and math.isnan(m["class_acc"][9])
    assert m["mean_class_acc"] == pytest.approx(float(per_acc[present].mean()), abs=1e-6)
    assert m["class_acc"][12] == 0  # present but never predicted
    # predicted but absent from the truth: IoU 0 (torchmetrics agrees)
    per_iou = MulticlassJaccardIndex(21, average="none", ignore_index=0)(pred, target)
    assert m["class_iou"][5] == 0 and torch.allclose(m["class_iou"][1:].float(), per_iou[1:], atol=1e-6)


def test_hand_computed_case():
    target = torch.tensor([[1, 1, 2, 0], [2, 2, 3, 0]])
    pred = torch.tensor([[1, 2, 2, 3], [2, 3, 3, 1]])
    cm = confusion_matrix(pred, target, num_classes=4)
    assert cm.tolist() == [[0, 0, 0, 0], [0, 1, 1, 0], [0, 0, 2, 1], [0, 0, 0, 1]]
    m = metrics_from_confusion(cm)
    assert m["overall_acc"] == pytest.approx(4 / 6)
    assert m["mean_class_acc"] == pytest.approx((1 / 2 + 2 / 3 + 1) / 3)
    # IoU: class 1: 1/(2+1-1)=1/2, class 2: 2/(3+3-2)=1/2, class 3: 1/(1+2-1)=1/2
    assert m["miou"] == pytest.approx(0.5)
    block = summary_block(torch.nn.functional.pad(cm, (0, 17, 0, 17)))
    assert block["class_acc"]["wall"] == pytest.approx(0.5) and block["class_acc"]["sofa"] is None
    assert "unlabelled" not in block["class_iou"]


def test_empty_and_bad_inputs():
    m = metrics_from_confusion(confusion_matrix(torch.ones(5), torch.zeros(5)))
    assert math.isnan(m["overall_acc"]) and math.isnan(m["mean_class_acc"]) and math.isnan(m["miou"])
    with pytest.raises(ValueError, match="shape"):
        confusion_matrix(torch.ones(5), torch.ones(4))
    with pytest.raises(ValueError, match="class ids"):
        confusion_matrix(torch.full((3,), 21), torch.ones(3))
    assert by_class_name(torch.tensor([math.nan, 0.5]), names=("a", "b")) == {"b": 0.5}
