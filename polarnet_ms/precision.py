"""Which floating-point precision the network runs in: ``auto`` | ``fp32`` | ``bf16``.

``auto`` means bf16 autocast (matrix products in bfloat16, reductions and the loss in float32) where
the hardware has native bf16: CUDA GPUs that support it, and CPUs with AVX512-BF16 or AMX, where
oneDNN runs bf16 matrix products several times faster than float32. Elsewhere float32.
"""

from __future__ import annotations

import torch

PRECISIONS = ("auto", "fp32", "bf16")


def native_bf16(device: torch.device) -> bool:
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def use_bf16(precision: str, device: torch.device) -> bool:
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r}: use one of {', '.join(PRECISIONS)}")
    return precision == "bf16" or (precision == "auto" and native_bf16(device))
