"""What the device can do: its bf16 support (`cpu_info`, `bf16_fast`) and a matmul's speed (`matmul_peak`).

    cpu_info()                  # {"model", "flags": {flag: bool | None}, "native_bf16": bool | None}
    matmul_peak("bf16", 1)      # GFLOP/s of a 256³ torch.matmul on one thread
    bf16_fast(device)           # (bf16 native and fast here?, why): CUDA with bf16, or a CPU whose bf16
                                # matmul measures >= FAST_BF16 x its fp32 one (a probe, once per process)
    choose_precision(p, device) # (the precision algo.precision=p trains in, why)

algo.precision=auto picks bf16 only where the bf16 learning verdict
(`BF16_VERDICT`; docs/training.md, The bf16 learning verdict) found that bf16 learns alike
fp32, and there only where `bf16_fast`; anywhere else fp32. A run keeps the precision it
started with (muscoord.learners.precision).

Without native bf16 (neither avx512_bf16 nor amx_bf16) a CPU emulates bf16 matmuls, many
times slower than fp32: the training run says so (`bf16_warning`, learners.packed), and the
bench skips its bf16 cells there.
"""

from __future__ import annotations

import platform
import time

import torch

from muscoord.threads import torch_threads

NATIVE_BF16_FLAGS = ("avx512_bf16", "amx_bf16")  # either: bf16 matmuls in hardware (x86)
FLAGS = ("avx512f", *NATIVE_BF16_FLAGS)
DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}

# The bf16 learning verdict (10 paired seeds, MC at 5 Hz substituted, 100k frames, bf16 against
# fp32 on a CPU with native bf16: experiment=bf16_verdict, muscoord.report.bf16_verdict), the one
# switch of algo.precision=auto:
#   None         not yet run: auto picks fp32 everywhere
#   "alike"      bf16 learns as fp32 does: auto picks bf16 where `bf16_fast`, else fp32
#   "differs"    bf16 learns otherwise: auto picks fp32 everywhere
#   "undecided"  run, but its CIs were too wide to tell either way: auto picks fp32 everywhere
BF16_VERDICT: str | None = "undecided"  # 2026-12-24, Zen 5 EPYC: docs/training.md
VERDICTS = (None, "alike", "differs", "undecided")
FAST_BF16 = 2.0  # a CPU's bf16 is native and fast where its bf16 matmul measures at least this x its fp32 one
PROBE_SECONDS = 0.3  # of each precision's matmul in auto's probe (both, with warm-ups: under a second)
_PROBE: dict = {}  # the probe's measurement, once per process: {"fp32": GFLOP/s, "bf16": GFLOP/s}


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
    with torch_threads(int(threads)):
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
    return 2 * size ** 3 / best / 1e9


def bf16_probe() -> dict:
    """{"fp32": GFLOP/s, "bf16": GFLOP/s} of a 256³ matmul on one thread, PROBE_SECONDS each:
    measured at the first call of the process (under a second), the same dict after."""
    if not _PROBE:
        _PROBE.update({p: matmul_peak(p, 1, seconds=PROBE_SECONDS) for p in ("fp32", "bf16")})
    return _PROBE


def bf16_fast(device) -> tuple[bool, str]:
    """(whether bf16 matmuls are native and fast on `device`, why in words): a CUDA device that
    supports bf16, or a CPU whose bf16 matmul measures at least FAST_BF16 x its fp32 one
    (`bf16_probe`: AMX and avx512_bf16 do, an emulating CPU runs bf16 ~10x slower)."""
    device = torch.device(device)
    if device.type == "cuda":
        ok = bool(torch.cuda.is_bf16_supported())
        return ok, f"the CUDA device {'supports' if ok else 'does not support'} bf16"
    rates = bf16_probe()
    speedup = rates["bf16"] / rates["fp32"]
    return speedup >= FAST_BF16, (f"{cpu_info()['model']}'s bf16 matmul measured {speedup:.2f}x its fp32 one "
                                  f"({rates['bf16']:.1f} against {rates['fp32']:.1f} GFLOP/s; native and fast at "
                                  f">= {FAST_BF16:g}x)")


def choose_precision(precision: str, device) -> tuple[str, str]:
    """(the precision algo.precision=`precision` trains in on `device`, why in one line). A fixed
    one is itself; auto is bf16 only where the verdict (BF16_VERDICT) is "alike" and `bf16_fast`
    (the probe runs only then), else fp32."""
    if precision != "auto":
        return precision, f"algo.precision={precision}, as configured"
    verdict = BF16_VERDICT
    if verdict not in VERDICTS:
        raise ValueError(f"muscoord.hardware.BF16_VERDICT={verdict!r}; allowed: "
                         + ", ".join(repr(v) for v in VERDICTS))
    if verdict is None:
        return "fp32", ("algo.precision=auto: the bf16 learning verdict is not yet run (muscoord.hardware."
                        "BF16_VERDICT), so auto picks fp32 everywhere -> fp32")
    if verdict == "differs":
        return "fp32", "algo.precision=auto: the bf16 learning verdict found bf16 learns unlike fp32 -> fp32"
    if verdict == "undecided":
        return "fp32", ("algo.precision=auto: the bf16 learning verdict could not tell bf16 from fp32 within its "
                        "margins (docs/training.md, The bf16 learning verdict) -> fp32")
    fast, why = bf16_fast(device)
    chosen = "bf16" if fast else "fp32"
    return chosen, f"algo.precision=auto: bf16 learns alike fp32 (the verdict), and {why} -> {chosen}"


def resolve_precision(precision: str, device) -> str:
    """algo.precision, with auto resolved (`choose_precision`, without the why)."""
    return choose_precision(precision, device)[0]


def bf16_warning(precision: str, device, recorded: bool = False) -> str | None:
    """One line when a run trains in bf16 on a CPU that emulates it, with what it costs here
    (a 256³ matmul in each precision, measured now); None otherwise. `recorded`: bf16 comes
    from the run folder's record of its first start (a resume keeps it), not from the config."""
    if torch.device(device).type != "cpu" or precision != "bf16":
        return None
    cpu = cpu_info()
    if cpu["native_bf16"] is not False:
        return None
    fp32, bf16 = (matmul_peak(p, 1, seconds=0.15) for p in ("fp32", "bf16"))
    cost = (f"its matmuls are emulated, {bf16:.1f} GFLOP/s against fp32's {fp32:.1f} here ({fp32 / bf16:.0f}x slower; "
            f"256³ matmul, one thread)")
    if recorded:
        return (f"bf16 kept from this run's first start (precision.json) on {cpu['model']}, which has no native bf16 "
                f"(no avx512_bf16 or amx_bf16): {cost}; a run keeps the precision it started with, so it trains on "
                f"in bf16 at that cost here (a CPU with avx512_bf16 or amx_bf16, or CUDA, runs it at full speed)")
    return (f"algo.precision=bf16 on {cpu['model']}, which has no native bf16 (no avx512_bf16 or amx_bf16): {cost}; "
            f"use algo.precision=fp32, or auto (fp32 on this CPU)")
