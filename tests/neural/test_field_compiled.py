"""mapper.compile: the field with torch.compile'd networks computes what the eager field computes."""

from __future__ import annotations

import pytest
import torch

from semmap.neural.field import SemanticField, cpp_compiler, render_rays

pytestmark = pytest.mark.usefixtures("one_torch_thread")
needs_compiler = pytest.mark.skipif(cpp_compiler() is None, reason="torch.compile on the CPU needs a C++ compiler")


def twin_fields():
    """Two fields with the same weights, the second with its networks compiled."""
    torch.manual_seed(0)
    eager = SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 5, feature_dim=3, geo_resolutions=(0.5, 0.25),
                          app_resolutions=(0.5, 0.25), channels=4, hidden=8)
    compiled = SemanticField(**eager.spec)
    compiled.load_state_dict(eager.state_dict())
    return eager, compiled.compile_networks()


@needs_compiler
def test_a_compiled_field_renders_and_trains_as_the_eager_one():
    eager, compiled = twin_fields()
    assert compiled.state_dict().keys() == eager.state_dict().keys()  # checkpoints stay interchangeable
    g = torch.Generator().manual_seed(1)
    origins = torch.rand(64, 3, generator=g) * 0.2 + 0.4
    dirs = torch.nn.functional.normalize(torch.randn(64, 3, generator=g), dim=1)
    t = torch.linspace(0.05, 0.5, 12).expand(64, 12).contiguous()
    losses = []
    for field in (eager, compiled):
        r = render_rays(field, origins, dirs, t)
        loss = r["rgb"].sum() + r["depth"].sum() + r["sem"][:, 1].sum() + r["feat"].sum()
        loss.backward()
        losses.append((r, {n: p.grad.clone() for n, p in field.named_parameters() if p.grad is not None}))
    (r_e, grads_e), (r_c, grads_c) = losses
    for key in ("rgb", "depth", "sem", "feat", "sdf"):
        torch.testing.assert_close(r_c[key], r_e[key], rtol=1e-4, atol=1e-5)
    assert grads_c.keys() == grads_e.keys() and len(grads_e) == len(list(eager.parameters()))
    for name, grad in grads_e.items():
        torch.testing.assert_close(grads_c[name], grad, rtol=1e-3, atol=1e-5, msg=name)
    with torch.no_grad():  # another size and no graph: what rendering a view asks
        torch.testing.assert_close(compiled(origins[:40])["sem"], eager(origins[:40])["sem"], rtol=1e-4, atol=1e-5)


def test_compiling_without_a_cpp_compiler_says_so(monkeypatch):
    monkeypatch.setenv("CXX", "no-such-compiler")
    monkeypatch.setattr("shutil.which", lambda name: None)
    with pytest.raises(RuntimeError, match="C\\+\\+ compiler"):
        SemanticField([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 5).compile_networks()
