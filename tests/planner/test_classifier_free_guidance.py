"""Classifier-free guidance of the ego by the other road users (SamplerConfig.guidance)."""

import numpy as np
import pytest
import torch

from conftest import make_scenario
from flowplan.checkpoint import load_checkpoint
from flowplan.core.errors import FlowplanError
from flowplan.planner import SamplerConfig, build_planner
from flowplan.planner.calibrate import calibrate_eta, write_calibration
from flowplan.planner.generators import guided_field


class Linear:
    """velocity(z, t, c) = (z + c's first 4 channels, log sigma = c[:, 0]): closed-form guidance."""

    def velocity(self, z, t, c):
        return z + c[:, None, None, :4], c[:, 0]


def test_guided_field_is_closed_form_on_the_ego_only():
    z = torch.randn(3, 6, 16, 4, generator=torch.Generator().manual_seed(0))
    a = torch.randn(3, 8, generator=torch.Generator().manual_seed(1))
    b = torch.randn(3, 8, generator=torch.Generator().manual_seed(2))
    idx = torch.tensor([0, 2])
    w = 1.8
    v, log_sigma = guided_field(Linear(), a.__getitem__, b.__getitem__, w)(z[idx], torch.zeros(2), idx)
    ego = z[idx, :1] + b[idx, None, None, :4] + w * (a[idx, None, None, :4] - b[idx, None, None, :4])
    torch.testing.assert_close(v[:, :1], ego)
    torch.testing.assert_close(v[:, 1:], z[idx, 1:] + a[idx, None, None, :4])  # agents: the full scene's
    torch.testing.assert_close(log_sigma, a[idx, 0])
    # w = 1 is the unguided field
    v1, _ = guided_field(Linear(), a.__getitem__, b.__getitem__, 1.0)(z[idx], torch.zeros(2), idx)
    torch.testing.assert_close(v1, z[idx] + a[idx, None, None, :4])


def test_guidance_moves_the_ego_plan_only_when_on(tiny):
    sc = make_scenario(seed=3)
    plain = build_planner("flow-adaptive", tiny[0], qp=None).plan(sc, num_samples=2, seed=0)
    same = build_planner("flow-adaptive", tiny[0], qp=None, sampler=SamplerConfig(eta=0.1)).plan(sc, num_samples=2, seed=0)
    guided = build_planner("flow-adaptive", tiny[0], qp=None,
                           sampler=SamplerConfig(eta=0.1, guidance=3.0)).plan(sc, num_samples=2, seed=0)
    assert np.array_equal(plain.ego_samples_unrefined_world, same.ego_samples_unrefined_world)
    assert np.abs(guided.ego_samples_unrefined_world - plain.ego_samples_unrefined_world).max() > 1e-4
    assert np.isfinite(guided.ego_samples_unrefined_world).all()
    with pytest.raises(FlowplanError, match="guidance"):
        SamplerConfig(guidance=0.5)


def test_calibration_stores_its_guidance(tiny, tmp_path):
    p = build_planner("flow-adaptive-noqp", tiny[0])
    cal = calibrate_eta(p, tiny[1], target_nfe=4, samples=8, iterations=12, guidance=1.8)
    ck = tmp_path / "cal.pt"
    ck.write_bytes(tiny[0].read_bytes())
    write_calibration(ck, cal)
    assert load_checkpoint(ck).sampler["guidance"] == pytest.approx(1.8)
    assert build_planner("flow-adaptive", ck).generator.sampler.guidance == pytest.approx(1.8)
    plain = calibrate_eta(p, tiny[1], target_nfe=4, samples=8, iterations=12)
    write_calibration(ck, plain)
    assert "guidance" not in load_checkpoint(ck).sampler  # unguided calibrations write what they did
