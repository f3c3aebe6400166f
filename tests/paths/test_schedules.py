"""The shared maths: the cosine diffusion schedule, the Karras levels and their time map, the consistency pair schedule."""


import pytest
import torch

from flowplan.paths.consistency import boundary_scales, flow_time, karras_sigmas, pair_sigma, sampling_sigmas
from flowplan.paths.diffusion import alpha_bar, flow_time as diffusion_flow_time, tau_of_alpha_bar


def test_cosine_schedule_ends():
    assert float(alpha_bar(torch.tensor(0.0))) == pytest.approx(1.0)
    assert float(alpha_bar(torch.tensor(1.0))) == pytest.approx(0.0, abs=1e-9)
    taus = torch.linspace(0, 1, 11)
    assert torch.all(torch.diff(alpha_bar(taus)) <= 0)
    assert torch.equal(diffusion_flow_time(torch.tensor([1.0, 0.0])), torch.tensor([0.0, 1.0]))


def test_karras_schedule_and_time_map():
    s = karras_sigmas(5, 0.002, 80.0, 7.0)
    assert float(s[0]) == pytest.approx(80.0) and float(s[-1]) == pytest.approx(0.002)
    mid = (80.0 ** (1 / 7) + 0.5 * (0.002 ** (1 / 7) - 80.0 ** (1 / 7))) ** 7
    assert float(s[2]) == pytest.approx(mid)
    # network time = flow time of the cosine-schedule tau with abar = 1 / (1 + sigma^2)
    sig = torch.tensor([0.002, 0.18, 1.0, 2.24, 16.8, 80.0], dtype=torch.float64)
    t = flow_time(sig)
    assert torch.allclose(alpha_bar(1.0 - t), 1.0 / (1.0 + sig**2), rtol=1e-9, atol=1e-12)
    assert torch.all(torch.diff(t) < 0) and float(t[0]) > 0.999 and float(t[-1]) < 0.01
    assert torch.allclose(tau_of_alpha_bar(alpha_bar(torch.linspace(0, 1, 11))), torch.linspace(0, 1, 11).double(),
                          atol=1e-6)
    c_skip, c_out, c_in = boundary_scales(sig, 0.002, 0.02, 1.0)
    assert float(c_skip[0]) == pytest.approx(1.0) and float(c_out[0]) == pytest.approx(0.0, abs=1e-12)
    assert float(c_skip[1]) == pytest.approx(0.02**2 / (0.178**2 + 0.02**2))  # ~G from the 4th sampling level up
    assert torch.allclose(c_in, 1.0 / torch.sqrt(1.0 + sig**2))
    four = sampling_sigmas(4)
    assert len(four) == 4 and float(four[0]) == pytest.approx(80.0) and torch.all(torch.diff(four) < 0)


def test_pair_schedule_halves_the_gap_per_stage():
    sig = torch.tensor([0.01, 0.5, 2.0, 40.0], dtype=torch.float64)
    assert torch.equal(pair_sigma(sig, 0), torch.full((4,), 0.002, dtype=torch.float64))  # stage 0: denoising
    n = 1.0 + 8.0 * torch.sigmoid(-sig)
    for stage in (1, 3, 6):
        r = pair_sigma(sig, stage)
        want = (sig * (1 - n / 2.0**stage)).clamp_min(0.002)
        assert torch.allclose(r, want) and torch.all(r < sig) and torch.all(r >= 0.002)
    gap3, gap4 = sig - pair_sigma(sig, 3), sig - pair_sigma(sig, 4)
    assert torch.allclose(gap4[2:], gap3[2:] / 2)  # where no clamp applies
