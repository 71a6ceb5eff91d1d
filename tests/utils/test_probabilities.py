"""one_hot and one_hot_first against torch's own one_hot (the reference), ids outside the classes clamped."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from semmap.utils.probabilities import one_hot, one_hot_first


def test_one_hot_matches_torch_with_classes_last_and_first():
    torch.manual_seed(0)
    labels = torch.randint(0, 21, (48, 64))
    reference = F.one_hot(labels, 21).float()  # (H,W,C)
    last = one_hot(labels, 21)
    first = one_hot_first(labels, 21)
    assert last.dtype == first.dtype == torch.float32
    assert torch.equal(last, reference)
    assert torch.equal(first, reference.permute(2, 0, 1)) and first.is_contiguous()
    assert torch.equal(first.sum(dim=0), torch.ones(48, 64))


def test_ids_outside_the_classes_are_clamped_and_fractions_refused():
    labels = torch.tensor([[-3, 0, 4, 9]], dtype=torch.int32)  # int32 ids as a PNG reader may give
    reference = F.one_hot(torch.tensor([[0, 0, 4, 4]]), 5).float()
    assert torch.equal(one_hot(labels, 5), reference)
    assert torch.equal(one_hot_first(labels, 5), reference.permute(2, 0, 1))
    assert one_hot_first(torch.tensor([2]), 3).tolist() == [[0.0], [0.0], [1.0]]
    for bad in (torch.tensor([1.7]), torch.tensor([True])):
        with pytest.raises(TypeError, match="class ids must be integers"):
            one_hot(bad, 3)
        with pytest.raises(TypeError, match="class ids must be integers"):
            one_hot_first(bad, 3)
