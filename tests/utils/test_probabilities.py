"""one_hot and one_hot_first against torch's own one_hot (the reference), ids outside the classes clamped."""

from __future__ import annotations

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


def test_ids_outside_the_classes_are_clamped():
    labels = torch.tensor([[-3, 0, 4, 9]], dtype=torch.int32)  # int32 ids as a PNG reader may give
    assert one_hot(labels, 5).argmax(dim=-1).tolist() == [[0, 0, 4, 4]]
    assert one_hot_first(labels, 5).argmax(dim=0).tolist() == [[0, 0, 4, 4]]
    assert one_hot_first(torch.tensor([2]), 3).tolist() == [[0.0], [0.0], [1.0]]
