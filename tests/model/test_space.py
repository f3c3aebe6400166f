"""The trajectory spaces: references in closed form, exact round trips, the untrained
residual model plans the reference, and fitted scales."""

import dataclasses

import torch

from conftest import TINY, make_scenario
from flowplan.data.dataset import collate
from flowplan.data.features import FeatureConfig, make_sample, sample_spec
from flowplan.data.normalize import Normalizer
from flowplan.model.config import SpaceConfig
from flowplan.model.space import TrajectorySpace
from flowplan.paths.reference import constant_velocity, hermite

FEAT = FeatureConfig(num_context=8, num_polylines=12)


def batch(n=4):
    items = []
    for i in range(n):
        s = make_sample(make_scenario(seed=i, num_agents=3 + i), 0, FEAT)
        items.append({k: getattr(s, k) for k in sample_spec(FEAT)})
    return collate(items)


def test_references_in_closed_form():
    cv = constant_velocity(torch.tensor([1.0, 2.0]), torch.tensor([3.0, -1.0]), 80)
    assert torch.allclose(cv[-1], torch.tensor([1 + 24.0, 2 - 8.0, 3.0, -1.0]))
    # a Hermite curve between states on one straight line at one speed is that line
    h = hermite(torch.zeros(2), torch.tensor([10.0, 0.0]), torch.tensor([80.0, 0.0]), torch.tensor([10.0, 0.0]), 80)
    assert torch.allclose(h[:, 0], torch.arange(1, 81) * 1.0, atol=1e-4) and torch.allclose(h[:, 2], torch.tensor(10.0))
    # its ends and end velocity are the given ones; its velocities are the positions' derivatives
    g = hermite(torch.zeros(2), torch.tensor([5.0, 0.0]), torch.tensor([30.0, 20.0]), torch.tensor([0.0, 5.0]), 80)
    assert torch.allclose(g[-1], torch.tensor([30.0, 20.0, 0.0, 5.0]), atol=1e-5)
    fd = (g[1:, :2] - g[:-1, :2]) / 0.1
    assert (fd - 0.5 * (g[1:, 2:] + g[:-1, 2:])).abs().max() < 1e-3


def test_states_layout_round_trip_is_the_per_step_normalisation():
    norm = Normalizer(torch.rand(2, 80, 4).double().numpy(), (torch.rand(2, 80, 4) + 0.5).double().numpy())
    sp = TrajectorySpace(SpaceConfig(), 5, 80, norm)
    b = batch()
    z, valid = sp.encode(b.target, b.target_valid, sp.reference_of(b))
    assert sp.length == 80 and sp.reference_of(b) is None
    back = sp.decode(z, None)
    assert torch.allclose(back[valid], b.target[valid], atol=1e-4)


def test_residual_spline_round_trip_smoothness_and_zero_is_the_reference():
    sp = TrajectorySpace(SpaceConfig(kind="residual-spline", basis=16), 5, 80)
    b = batch()
    sp.fit_scale([b])
    assert sp.length == 16 and (sp.coef_scale > 0).all()
    ref = sp.reference_of(b)
    z, zvalid = sp.encode(b.target, b.target_valid, ref)
    assert z.shape == (4, 6, 16, 4) and zvalid.shape == (4, 6, 16)
    back = sp.decode(z, ref)
    valid = b.target_valid & zvalid[..., :1]
    # the synthetic agents drive straight at constant speed: the fit is exact up to the ridge
    assert (back - b.target)[valid].abs().max() < 0.05
    assert torch.allclose(sp.decode(torch.zeros_like(z), ref), ref)  # z = 0 is the reference
    noisy = sp.decode(torch.randn_like(z), ref)
    jerk = noisy[..., :2].diff(n=3, dim=2).abs().amax() / 0.1**3
    rough = sp.decode(torch.zeros_like(z), ref)[..., :2] + torch.randn(4, 6, 80, 2) * 0.05
    assert jerk < rough.diff(n=3, dim=2).abs().amax() / 0.1**3  # a spline sample is smooth by construction


def test_residual_model_trains_and_plans(train_cache, tmp_path):
    from conftest import tiny_run
    from flowplan.planner import build_planner
    from flowplan.train.trainer import Trainer, export_weights

    model = dataclasses.replace(TINY, space=SpaceConfig(kind="residual-spline", basis=16))
    run = dataclasses.replace(tiny_run("flow", 3), model=model)
    tr = Trainer(run, train_cache, tmp_path / "run", progress=False)
    assert not torch.allclose(tr.model.space.coef_scale, torch.ones_like(tr.model.space.coef_scale))
    tr.fit()
    ck = export_weights(tmp_path / "run" / "checkpoints" / "last.pt", tmp_path / "w.pt")
    p = build_planner("flow-euler-5", ck)
    plan = p.plan(make_scenario(seed=3), num_samples=2, seed=0)
    assert plan.ego_plan_world.shape == (80, 2) and torch.isfinite(torch.tensor(plan.agents_pred_world)).all()
    # the transformer has its own spline head: it trains on the states layout whatever the preset says
    tf = Trainer(dataclasses.replace(run, method="transformer"), train_cache, tmp_path / "t", progress=False)
    assert tf.cfg.model.space.kind == "states"


def test_route_reference_with_a_no_goal_scale_group():
    """``free_goal``: samples without a goal (an all-zero goal vector) use the third group's scales
    in every map; fitted from the same batches with their goals removed."""
    sp = TrajectorySpace(SpaceConfig(kind="residual-spline", reference="route", free_goal=True), 5, 80)
    b = batch()
    sp.fit_scale([b])
    assert sp.coef_scale.shape == (3, 16, 4)
    assert not torch.allclose(sp.coef_scale[0], sp.coef_scale[2])
    free = dataclasses.replace(b, goal=torch.zeros_like(b.goal))
    for bb in (b, free):
        ref = sp.reference_of(bb)
        z, zvalid = sp.encode(bb.target, bb.target_valid, ref, bb.goal)
        back = sp.decode(z, ref, bb.goal)
        valid = bb.target_valid & zvalid[..., :1]
        assert (back - bb.target)[valid].abs().max() < 0.05
    # the ego slot of a goal-less sample is scaled by group 2, the agents by group 1 either way
    ref = sp.reference_of(free)
    z, _ = sp.encode(free.target, free.target_valid, ref, free.goal)
    z_as_goal, _ = sp.encode(free.target, free.target_valid, ref, None)
    torch.testing.assert_close(z[:, 0] * sp.coef_scale[2], z_as_goal[:, 0] * sp.coef_scale[0])
    torch.testing.assert_close(z[:, 1:], z_as_goal[:, 1:])
