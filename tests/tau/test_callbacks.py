import pytest
import torch

from callbacks.ssl_monitor import il_by_time_bucket, ssl_term_summary


def test_ssl_term_summary_hand_values():
    w = torch.tensor([[0.2, 1.1, 0.0], [5.0, 0.5, 1.0]])
    cos = torch.tensor([[0.5, 0.2, 0.9], [0.1, 0.3, 0.4]])
    ratio = torch.tensor([[[0.01, 0.1], [2.0, 0.0], [100.0, 100.0]], [[6.0, 7.0], [0.5, 0.5], [1.0, 1.0]]])
    pad = torch.tensor([[False, False, True], [False, False, False]])
    out = ssl_term_summary(w, cos, ratio, pad, [3, 6, 9], 0.2, 5.0)
    assert out["ssl/weight_mean/d3"] == pytest.approx(2.6)
    assert out["ssl/weight_mean/d9"] == pytest.approx(1.0)  # the padded sample is excluded
    assert out["ssl/cos_loss/d6"] == pytest.approx(0.25)
    # valid sensor ratios: 0.01 0.1 2.0 0.0 | 6 7 .5 .5 1 1 -> 3 of 10 below 0.2, 2 above 5.0
    assert out["ssl/frac_clipped_min"] == pytest.approx(0.3)
    assert out["ssl/frac_clipped_max"] == pytest.approx(0.2)
    assert out["ssl/frac_offsets_padded"] == pytest.approx(1 / 6)


def test_il_by_time_bucket():
    il = torch.tensor([1.0, 2.0, 3.0, 5.0])
    t = torch.tensor([0.1, 0.2, 0.6, 1.0])
    out = il_by_time_bucket(il, t)
    assert out == {"il_by_t/0.00-0.25": 1.5, "il_by_t/0.50-0.75": 3.0, "il_by_t/0.75-1.00": 5.0}
