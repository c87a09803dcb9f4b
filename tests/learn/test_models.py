"""The MLP's layers: an aligned linear layer is an ``nn.Linear`` in its parameters, outputs and gradients."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from unitracker.learn.models import AlignedLinear, build_mlp

DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA"))]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("in_features", [7, 8, 1263])
def test_an_aligned_linear_layer_computes_what_nn_linear_does(device, in_features):
    generator = torch.Generator().manual_seed(in_features)
    plain = nn.Linear(in_features, 33).to(device)
    aligned = AlignedLinear(in_features, 33).to(device)
    aligned.load_state_dict(plain.state_dict())
    x = torch.randn(65, in_features, generator=generator).to(device)
    out_plain, out_aligned = plain(x), aligned(x)
    torch.testing.assert_close(out_aligned, out_plain, rtol=1e-5, atol=1e-5)
    upstream = torch.randn(out_plain.shape, generator=generator).to(device)
    out_plain.backward(upstream)
    out_aligned.backward(upstream)
    for mine, theirs in zip(aligned.parameters(), plain.parameters()):
        assert mine.grad.shape == theirs.grad.shape
        torch.testing.assert_close(mine.grad, theirs.grad, rtol=1e-5, atol=1e-4)


def test_the_mlp_is_built_of_aligned_layers_with_nn_linear_state():
    mlp = build_mlp(1263, (64, 32), 23, hidden_gain=1.0, output_gain=0.01, generator=torch.Generator().manual_seed(0))
    linears = [module for module in mlp if isinstance(module, nn.Linear)]
    assert len(linears) == 3 and all(isinstance(module, AlignedLinear) for module in linears)
    assert [tuple(value.shape) for value in mlp.state_dict().values()] == [(64, 1263), (64,), (32, 64), (32,),
                                                                            (23, 32), (23,)]
