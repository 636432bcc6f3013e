"""Gemma pieces: (1 + w) RMSNorm, adaRMSNorm, rotary embeddings."""

import torch

from tau.backbone.gemma import AdaRMSNorm, RMSNorm, apply_rotary, gated_residual, rotary_cos_sin


def test_rmsnorm_uses_one_plus_weight():
    x = torch.randn(2, 3, 8)
    norm = RMSNorm(8)
    with torch.no_grad():
        norm.weight.fill_(0.5)
    expected = x / torch.sqrt(x.pow(2).mean(-1, keepdim=True) + 1e-6) * 1.5
    torch.testing.assert_close(norm(x)[0], expected)


def test_adarmsnorm_zero_modulation_is_rmsnorm_with_closed_gate():
    x, cond = torch.randn(2, 3, 8), torch.randn(2, 5)
    out, gate = AdaRMSNorm(8, cond_dim=5)(x, cond)
    torch.testing.assert_close(out, RMSNorm(8)(x)[0])
    assert torch.equal(gate, torch.zeros(2, 1, 8))
    assert torch.equal(gated_residual(x, torch.randn_like(x), gate), x)


def test_adarmsnorm_scale_shift_gate_order():
    x, cond = torch.randn(2, 3, 4), torch.zeros(2, 5)
    norm = AdaRMSNorm(4, cond_dim=5)
    with torch.no_grad():
        norm.dense.bias.copy_(torch.tensor([1.0] * 4 + [2.0] * 4 + [3.0] * 4))  # scale | shift | gate
    out, gate = norm(x, cond)
    torch.testing.assert_close(out, RMSNorm(4)(x)[0] * 2.0 + 2.0)
    assert torch.equal(gate, torch.full((2, 1, 4), 3.0))


def test_rotary_scores_depend_only_on_relative_position():
    gen = torch.Generator().manual_seed(0)
    q, k = torch.randn(1, 1, 1, 16, generator=gen), torch.randn(1, 1, 1, 16, generator=gen)

    def score(pq, pk):
        cq, sq = rotary_cos_sin(torch.tensor([[pq]]), 16)
        ck, sk = rotary_cos_sin(torch.tensor([[pk]]), 16)
        return (apply_rotary(q, cq, sq) * apply_rotary(k, ck, sk)).sum()

    torch.testing.assert_close(score(3, 1), score(12, 10))
    cos, sin = rotary_cos_sin(torch.tensor([[0]]), 16)
    torch.testing.assert_close(apply_rotary(q, cos, sin), q)


def test_rotary_half_split_convention():
    x = torch.zeros(1, 1, 1, 4)
    x[..., 0] = 1.0  # first half, frequency index 0 (theta^0 = 1 rad per position)
    cos, sin = rotary_cos_sin(torch.tensor([[1]]), 4)
    out = apply_rotary(x, cos, sin)[0, 0, 0]
    one = torch.tensor(1.0)
    torch.testing.assert_close(out, torch.tensor([one.cos(), 0.0, one.sin(), 0.0]))
