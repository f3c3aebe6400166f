"""The CPU facts behind the defaults: native bf16 from the flags, the precision ``auto`` picks,
and the warning for bf16 on a CPU without native bf16."""

import pytest
import torch

from flowplan.core import machine


def _flags(monkeypatch, flags):
    monkeypatch.setattr(machine, "cpu_info", lambda: {"model": "test cpu", "flags": flags, "cores": 2, "torch": "x"})


def test_cpu_info_names_the_model_and_the_flags_of_interest():
    info = machine.cpu_info()
    assert info["model"] and info["cores"] >= 1 and info["torch"] == torch.__version__
    assert info["flags"] is None or set(info["flags"]) <= set(machine.FLAGS_OF_INTEREST)


@pytest.mark.parametrize("flags,native", [(["avx2", "fma"], False), (["avx2", "avx512f", "avx512bw"], False),
                                          (["avx512f", "avx512_bf16"], True), (["amx_tile", "amx_bf16"], True)])
def test_auto_precision_is_bf16_gemm_only_for_wide_networks_on_native_bf16(monkeypatch, flags, native):
    _flags(monkeypatch, flags)
    assert machine.native_bf16() is native
    assert machine.auto_precision(256) == ("bf16-gemm" if native else "fp32")
    assert machine.auto_precision(64) == "fp32"  # cpu-small: fp32 was faster even with AMX
    assert machine.auto_precision(512, device="cuda") == "fp32"


def test_bf16_on_a_cpu_without_native_bf16_warns(monkeypatch):
    from flowplan.model.config import EncoderConfig, ModelConfig
    from flowplan.model.flow import FlowPlannerNet
    from flowplan.planner import backends

    monkeypatch.setattr(backends, "native_bf16", lambda: False)
    net = FlowPlannerNet(ModelConfig(encoder=EncoderConfig(d_model=16, layers=1, heads=2, context_dim=16)))
    with pytest.warns(RuntimeWarning, match="no native bf16"):
        backends.TorchBackend(net, precision="bf16-encoder")
