"""What the CPU can do: its bf16 support (`cpu_info`) and a matmul's speed (`matmul_peak`).

    cpu_info()                  # {"model", "flags": {flag: bool | None}, "native_bf16": bool | None}
    matmul_peak("bf16", 1)      # GFLOP/s of a 256³ torch.matmul on one thread
    bf16_is_native(device)      # where algo.precision=auto picks bf16: CUDA, or a CPU with AMX

Without native bf16 (neither avx512_bf16 nor amx_bf16) a CPU emulates bf16 matmuls, many
times slower than fp32: the training run says so (learners.packed), and the bench skips
its bf16 cells there.
"""

from __future__ import annotations

import platform
import time

import torch

NATIVE_BF16_FLAGS = ("avx512_bf16", "amx_bf16")  # either: bf16 matmuls in hardware (x86)
FLAGS = ("avx512f", *NATIVE_BF16_FLAGS)
DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}


def cpu_info(path: str = "/proc/cpuinfo") -> dict:
    """{"model": the CPU's model name, "flags": {flag: present} for FLAGS, "native_bf16": whether
    any of NATIVE_BF16_FLAGS is present}. Where `path` cannot be read (not Linux) the model is
    `platform`'s and every flag, and native_bf16, is None (not known)."""
    model, flags = None, None
    try:
        with open(path) as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and model is None:
                    model = value.strip()
                elif key in ("flags", "Features") and flags is None:  # x86, arm
                    flags = set(value.split())
                if model is not None and flags is not None:
                    break
    except OSError:
        pass
    model = model or platform.processor() or platform.machine() or "unknown CPU"
    present = {flag: (flag in flags) if flags is not None else None for flag in FLAGS}
    native = any(present[f] for f in NATIVE_BF16_FLAGS) if flags is not None else None
    return {"model": model, "flags": present, "native_bf16": native}


def matmul_peak(precision: str, threads: int, size: int = 256, seconds: float = 1.0) -> float:
    """GFLOP/s of a size x size x size `torch.matmul` (2 size³ FLOPs) in `precision` ("fp32" or
    "bf16" tensors) on `threads` torch threads: the best of chunks of ~seconds/20 over `seconds`."""
    saved = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        g = torch.Generator().manual_seed(0)
        a, b = (torch.randn(size, size, generator=g).to(DTYPES[precision]) for _ in range(2))
        out = torch.empty(size, size, dtype=DTYPES[precision])
        clock = time.perf_counter
        start = clock()
        n = 0
        while n < 3 or clock() - start < min(0.05, seconds / 10):  # warm-up, and one matmul's time
            torch.matmul(a, b, out=out)
            n += 1
        chunk = max(1, int(seconds / 20 / ((clock() - start) / n)))
        best, end = float("inf"), clock() + seconds
        while True:
            t0 = clock()
            for _ in range(chunk):
                torch.matmul(a, b, out=out)
            best = min(best, (clock() - t0) / chunk)
            if clock() >= end:
                break
    finally:
        torch.set_num_threads(saved)
    return 2 * size ** 3 / best / 1e9


def bf16_is_native(device: torch.device) -> bool:
    """Whether bf16 matmuls are fast here: a CUDA device that supports bf16, or a CPU with
    AMX (amx_bf16); algo.precision=auto picks bf16 only then."""
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    return bool(cpu_info()["flags"].get("amx_bf16"))


def resolve_precision(precision: str, device) -> str:
    """algo.precision, with auto resolved: bf16 where its matmuls are native (CUDA, an AMX CPU), else fp32."""
    if precision == "auto":
        return "bf16" if bf16_is_native(torch.device(device)) else "fp32"
    return precision


def bf16_warning(precision: str, device) -> str | None:
    """One line when bf16 was asked for on a CPU that emulates it, with what it costs here
    (a 256³ matmul in each precision, measured now); None otherwise."""
    if torch.device(device).type != "cpu" or precision != "bf16":
        return None
    cpu = cpu_info()
    if cpu["native_bf16"] is not False:
        return None
    fp32, bf16 = (matmul_peak(p, 1, seconds=0.15) for p in ("fp32", "bf16"))
    return (f"algo.precision=bf16 on {cpu['model']}, which has no native bf16 (no avx512_bf16 or amx_bf16): its "
            f"matmuls are emulated, {bf16:.1f} GFLOP/s against fp32's {fp32:.1f} here ({fp32 / bf16:.0f}x slower; "
            f"256³ matmul, one thread); use algo.precision=fp32, or auto (fp32 on this CPU)")
