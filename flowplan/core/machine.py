"""What CPU this is, for the defaults that depend on it and for every benchmark record.

bf16 arithmetic is fast only on CPUs with native bf16 instructions (Intel AMX, AVX512-BF16): a
2048 x 2048 bf16 matmul ran at 0.3 GFLOP/s on a 2-core AMD EPYC with AVX2 only, against 104
GFLOP/s in fp32 (torch 2.13, 2 threads) -- there every bf16 path is hundreds of times slower --
while on an Intel Xeon with AMX the paper U-Net's bf16 GEMMs ran 2-3x faster than fp32, and on an
AMD EPYC with AVX512-BF16 (no AMX) the paper preset's online tick ran 2.2x faster in bf16-gemm
(docs/planner.md).
"""

from __future__ import annotations

import functools
import os
import platform

import torch

#: the CPU flags that decide a fast path, as /proc/cpuinfo spells them
FLAGS_OF_INTEREST = ("avx2", "fma", "avx512f", "avx512bw", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16")


@functools.lru_cache(maxsize=1)
def cpu_info() -> dict:
    """{"model", "flags" (those of :data:`FLAGS_OF_INTEREST` it has; None where unknown), "cores",
    "torch"}: what a benchmark record says it ran on."""
    model, flags = platform.processor() or platform.machine(), None
    try:
        with open("/proc/cpuinfo") as f:
            text = f.read()
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and model == (platform.processor() or platform.machine()):
            model = value.strip()
        elif key == "flags" and flags is None:
            have = set(value.split())
            flags = [f for f in FLAGS_OF_INTEREST if f in have]
    return {"model": model, "flags": flags, "cores": os.cpu_count(), "torch": torch.__version__}


def native_bf16() -> bool:
    """Whether this CPU has native bf16 instructions (AMX or AVX512-BF16) that oneDNN uses; where
    the flags are unknown (not Linux), PyTorch's own test of oneDNN's bf16 support decides."""
    flags = cpu_info()["flags"]
    if flags is None:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    return "amx_bf16" in flags or "avx512_bf16" in flags


#: the narrowest encoder (d_model) for which bf16-gemm beat fp32 on a CPU with native bf16: the
#: paper preset's 256 did (2-3x per GEMM); cpu-small's 64 did not (13.6 ms against fp32's less)
BF16_MIN_WIDTH = 256


def auto_precision(d_model: int, device: str = "cpu") -> str:
    """The precision ``"auto"`` stands for: ``bf16-gemm`` on a CPU with native bf16 for a network
    at least :data:`BF16_MIN_WIDTH` wide, else ``fp32`` (also on GPUs: not measured there)."""
    if device == "cpu" and d_model >= BF16_MIN_WIDTH and native_bf16():
        return "bf16-gemm"
    return "fp32"


__all__ = ["BF16_MIN_WIDTH", "FLAGS_OF_INTEREST", "auto_precision", "cpu_info", "native_bf16"]
