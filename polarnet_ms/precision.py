"""Which floating-point precision the network runs in: ``auto`` | ``fp32`` | ``bf16``, and why.

``auto`` means bf16 autocast (matrix products in bfloat16, reductions and the loss in float32) where
the hardware computes bf16 natively, float32 elsewhere:
- CUDA: devices that support bf16 (``torch.cuda.is_bf16_supported``);
- x86 CPUs: AMX (``amx_bf16``) or AVX512-BF16 (``avx512_bf16``) in /proc/cpuinfo's flags, where oneDNN's
  bf16 products run 2-6x faster than float32. oneDNN also *accepts* bf16 on any AVX512 CPU
  (``torch.ops.mkldnn._is_mkldnn_bf16_supported()``, which ``auto`` used before, is true there), and torch
  on AVX2 ones, but both convert to float32 around the products: slower than float32, so ``auto`` never
  picks bf16 there;
- Arm CPUs: the BF16 extension (``bf16`` in /proc/cpuinfo's Features);
- anything else (no /proc/cpuinfo, unknown flags): float32.
``choose`` returns the decision with its reason, which the training run and the benchmark print.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import torch

PRECISIONS = ("auto", "fp32", "bf16")
NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16", "bf16")   # x86 AMX, x86 AVX512-BF16, Arm FEAT_BF16


@dataclass(frozen=True)
class Precision:
    bf16: bool
    reason: str

    @property
    def name(self) -> str:
        return "bf16" if self.bf16 else "fp32"

    def __str__(self) -> str:
        return f"{self.name} ({self.reason})"


@lru_cache(maxsize=1)
def cpu_flags() -> frozenset[str] | None:
    """The CPU's feature flags from /proc/cpuinfo (x86 ``flags``, Arm ``Features``), None where unreadable."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("flags", "Features"):
                    return frozenset(value.split())
    except OSError:
        pass
    return None


def cpu_bf16(flags: frozenset[str] | None = None) -> Precision:
    """Whether this CPU multiplies bf16 natively, and the evidence."""
    flags = cpu_flags() if flags is None else flags
    capability = torch.backends.cpu.get_cpu_capability()
    if flags is None:
        return Precision(False, f"CPU flags unreadable (no /proc/cpuinfo; torch capability {capability}): float32")
    native = [f for f in NATIVE_BF16_FLAGS if f in flags]
    if native:
        return Precision(True, f"native bf16 on this CPU: {', '.join(native)}")
    has = [f for f in ("avx512f", "avx512_core", "avx512bw", "avx2", "asimd") if f in flags][:2]
    return Precision(False, f"no native bf16 on this CPU ({', '.join(has) or capability}; no AMX-BF16, AVX512-BF16 "
                            "or Arm BF16): bf16 would be emulated, slower than float32")


def native_bf16(device: torch.device) -> bool:
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return device.type == "cpu" and cpu_bf16().bf16


def choose(precision: str, device: torch.device) -> Precision:
    """``--precision`` on ``device`` -> the precision to run in and why."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r}: use one of {', '.join(PRECISIONS)}")
    device = torch.device(device)
    if device.type == "cuda":
        hw = Precision(torch.cuda.is_bf16_supported(), "CUDA device " + ("with" if torch.cuda.is_bf16_supported()
                                                                         else "without") + " bf16")
    elif device.type == "cpu":
        hw = cpu_bf16()
    else:
        hw = Precision(False, f"{device.type} device: bf16 support not checked")
    if precision == "fp32":
        return Precision(False, "--precision fp32")
    if precision == "bf16":
        return Precision(True, "--precision bf16" + ("" if hw.bf16 else f"; {hw.reason}"))
    return Precision(hw.bf16, f"auto: {hw.reason}")


def use_bf16(precision: str, device: torch.device) -> bool:
    return choose(precision, device).bf16
