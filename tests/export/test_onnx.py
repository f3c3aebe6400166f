"""ONNX export: parity with eager PyTorch, and the onnxruntime backend's plans."""

import json

import numpy as np
import pytest

from conftest import make_scenario
from flowplan.core.errors import FlowplanError
from flowplan.export import OnnxOptions, export_onnx
from flowplan.planner import SamplerConfig, build_planner


def test_onnx_export_parity_and_backend(tiny, tmp_path, tiny_checkpoints):
    out = export_onnx(tiny[0], tmp_path / "onnx")
    meta = json.loads((out / "meta.json").read_text())
    par = meta["parity"]
    assert par["c"] <= 1e-4 * max(1.0, par["c_scale"]) and par["v"] <= 1e-4 * max(1.0, par["v_scale"])
    assert par["log_sigma"] < 1e-4
    sc = make_scenario(seed=4)
    euler4 = SamplerConfig(method="euler", steps=4)
    t = build_planner("flow-adaptive", tiny[0], sampler=euler4)
    o = build_planner("flow-adaptive", out, sampler=euler4)  # an export folder runs on onnxruntime
    o2 = build_planner("flow-adaptive", tiny[0], backend="onnx", onnx=OnnxOptions(tmp_path / "o2"), sampler=euler4)
    pt, po, po2 = (p.plan(sc, num_samples=2, seed=3) for p in (t, o, o2))
    assert np.abs(pt.ego_samples_unrefined_world - po.ego_samples_unrefined_world).max() < 1e-3
    assert np.abs(pt.agents_pred_world - po.agents_pred_world).max() < 1e-3
    assert np.array_equal(po.ego_samples_unrefined_world, po2.ego_samples_unrefined_world)
    with pytest.raises(FlowplanError, match="only the flow planner is exported"):
        export_onnx(tiny_checkpoints["transformer"], tmp_path / "t")


def test_slot_context_and_residual_space_export_and_agree(train_cache, tmp_path):
    import dataclasses

    from conftest import TINY, tiny_run
    from flowplan.model.config import SpaceConfig
    from flowplan.train.trainer import Trainer, export_weights

    model = dataclasses.replace(TINY, space=SpaceConfig(kind="residual-spline", basis=16))
    Trainer(dataclasses.replace(tiny_run("flow", 2), model=model), train_cache, tmp_path / "run", progress=False).fit()
    ck = export_weights(tmp_path / "run" / "checkpoints" / "last.pt", tmp_path / "v2.pt")
    out = export_onnx(ck, tmp_path / "onnx")
    par = json.loads((out / "meta.json").read_text())["parity"]
    assert par["c"] <= 1e-4 * max(1.0, par["c_scale"]) and par["v"] <= 1e-4 * max(1.0, par["v_scale"])
    sc = make_scenario(seed=4)
    euler4 = SamplerConfig(method="euler", steps=4)
    pt = build_planner("flow-adaptive", ck, sampler=euler4, qp=None).plan(sc, num_samples=2, seed=3)
    po = build_planner("flow-adaptive", out, sampler=euler4, qp=None).plan(sc, num_samples=2, seed=3)
    assert np.abs(pt.ego_samples_unrefined_world - po.ego_samples_unrefined_world).max() < 1e-3
    assert np.abs(pt.agents_pred_world - po.agents_pred_world).max() < 1e-3
