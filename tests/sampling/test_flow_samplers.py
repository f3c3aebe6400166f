"""Samplers on closed-form velocity fields."""

import math

import pytest
import torch

from flowplan.sampling import adaptive_euler, euler, heun


def straight(z1):
    """The optimal-transport field of a single target: v = (z1 - z) / (1 - t)."""
    def field(z, t, idx):
        return (z1[idx] - z) / (1 - t).view(-1, 1).clamp_min(1e-9)
    return field


def test_euler_is_exact_on_straight_paths():
    z0, z1 = torch.randn(4, 3, dtype=torch.float64), torch.randn(4, 3, dtype=torch.float64)
    for k in (1, 3, 7):
        r = euler(straight(z1), z0, k)
        torch.testing.assert_close(r.z, z1, rtol=0, atol=1e-12)
        assert r.nfe.tolist() == [k] * 4 and len(r.times[0]) == k + 1


def test_euler_and_heun_orders_on_exponential_growth():
    # dz/dt = z: z(1) = e * z(0); Euler error O(1/K), Heun O(1/K^2)
    field = lambda z, t, idx: z  # noqa: E731
    z0 = torch.ones(1, 1, dtype=torch.float64)
    e = [abs(euler(field, z0, k).z.item() - math.e) for k in (10, 20)]
    h = [abs(heun(field, z0, k).z.item() - math.e) for k in (10, 20)]
    assert 1.8 < e[0] / e[1] < 2.2 and 3.6 < h[0] / h[1] < 4.4
    assert heun(field, z0, 4).nfe.item() == 8


def test_adaptive_rule_with_known_sigma():
    # sigma = 0.25 for sample 0 and 0.05 for sample 1; eta = 0.1 -> eps = 0.4 and 2.0 (clipped to 1 - t)
    sig = torch.tensor([0.25, 0.05], dtype=torch.float64)
    calls = []

    def field(z, t, idx):
        calls.append(idx.tolist())
        return torch.zeros_like(z), torch.log(sig[idx])

    r = adaptive_euler(field, torch.zeros(2, 1, dtype=torch.float64), eta=0.1)
    assert r.nfe.tolist() == [3, 1]
    torch.testing.assert_close(r.times[0], torch.tensor([0.0, 0.4, 0.8, 1.0], dtype=torch.float64))
    torch.testing.assert_close(r.times[1], torch.tensor([0.0, 1.0], dtype=torch.float64))
    assert calls == [[0, 1], [0], [0]]  # the finished sample is not evaluated again


def test_adaptive_minimum_step_and_cap():
    field = lambda z, t, idx: (torch.zeros_like(z), torch.full((len(idx),), 10.0))  # noqa: E731  huge sigma
    r = adaptive_euler(field, torch.zeros(1, 1), eta=0.1, eps_min=0.25)
    assert r.nfe.item() == 4  # eps clipped up to eps_min
    r = adaptive_euler(field, torch.zeros(1, 1), eta=0.1, eps_min=0.01, max_nfe=5)
    assert r.nfe.item() == 5 and r.times[0][-1].item() == pytest.approx(1.0)


def test_adaptive_exact_on_straight_paths():
    z0, z1 = torch.randn(3, 2, dtype=torch.float64), torch.randn(3, 2, dtype=torch.float64)
    base = straight(z1)
    r = adaptive_euler(lambda z, t, i: (base(z, t, i), torch.full((len(i),), math.log(0.3))), z0)
    torch.testing.assert_close(r.z, z1, rtol=0, atol=1e-9)


def test_seeded_sampling_is_deterministic():
    field = lambda z, t, idx: (torch.sin(z) - t.view(-1, 1), torch.zeros(len(idx)))  # noqa: E731
    a = adaptive_euler(field, torch.randn(5, 4, generator=torch.Generator().manual_seed(0)), eta=0.3)
    b = adaptive_euler(field, torch.randn(5, 4, generator=torch.Generator().manual_seed(0)), eta=0.3)
    assert torch.equal(a.z, b.z) and torch.equal(a.nfe, b.nfe)


