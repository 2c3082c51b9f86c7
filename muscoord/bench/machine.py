"""What this machine can do, so that `python -m runners.bench train` reads its figures against limits.

    cpu_info()                       # {"model", "flags": {flag: bool | None}, "native_bf16": bool | None}
    matmul_peaks()                   # {precision: {threads: GFLOP/s}} of a 256³ torch.matmul
    SAC_UPDATE_GFLOP                 # the matmul work of one SAC update at the bench's sizes (≈ 0.58)
    updates_limit(peaks, p, t)       # learner-updates/s if every FLOP ran at the matmul peak
    frame_limit(peaks, p, t, env)    # core-ms per learner-frame likewise, plus the env's measured part

A limit is what the matmuls alone would allow at the measured peak: the update's FLOPs
(`sac_update_flops`) over the peak per core (the best per-thread rate measured, normally
one thread's; the 2-thread peak is printed to show how the matmul scales). Elementwise
work, Adam, sampling and Python are not in it, so a measured figure lies on the slow side
of its limit, and measured / limit says how far. (bf16: the peak is of bf16 tensors; on a
CPU without native bf16 both are emulated and the update's mixed shapes may beat it.)
"""

from __future__ import annotations



from muscoord.hardware import DTYPES, FLAGS, NATIVE_BF16_FLAGS, cpu_info, matmul_peak  # noqa: F401 (the bench's API)

# The bench's learner sizes: monoped MC (observation 11, action 8), conf/algo/sac.yaml (256 x 256, batch 256).
OBS_DIM, ACTION_DIM, HIDDEN, BATCH = 11, 8, (256, 256), 256


def format_cpu_line(info: dict) -> str:
    def said(v):
        return "?" if v is None else ("yes" if v else "no")

    flags = ", ".join(f"{flag} {said(v)}" for flag, v in info["flags"].items())
    return f"cpu: {info['model']} ({flags}; native bf16: {said(info['native_bf16'])})"


def matmul_peaks(precisions=("fp32", "bf16"), threads=(1, 2), size: int = 256, seconds: float = 1.0,
                 rounds: int = 3) -> dict:
    """{precision: {threads: GFLOP/s}}, all measured now: `rounds` rounds of `seconds / rounds`
    each, every (threads, precision) in every round, the best kept, so that a minute when
    another process holds a core (OpenMP's second thread then waits) lands on a round of each."""
    peaks = {p: {t: 0.0 for t in threads} for p in precisions}
    for _ in range(rounds):
        for t in threads:
            for p in precisions:
                peaks[p][t] = max(peaks[p][t], matmul_peak(p, t, size=size, seconds=seconds / rounds))
    return peaks


def format_peaks(peaks: dict, size: int = 256) -> str:
    parts = []
    for p, by_threads in peaks.items():
        rates = ", ".join(f"{t} thread{'s' if t != 1 else ''} {g:,.1f}" for t, g in by_threads.items())
        parts.append(f"{p} {rates}")
    return (f"matmul peak ({size}x{size}x{size} torch.matmul, best chunk, GFLOP/s): {'; '.join(parts)}\n"
            f"SAC update: {SAC_UPDATE_GFLOP:.3f} GFLOP (obs {OBS_DIM}, action {ACTION_DIM}, "
            f"{'x'.join(map(str, HIDDEN))}, batch {BATCH}, twin Q; sac_update_flops)")


def _layers(n_in: int, hidden, n_out: int) -> list[int]:
    """Forward FLOPs per sample of each Linear of an MLP n_in -> hidden... -> n_out: 2 in out."""
    widths = [int(n_in), *(int(h) for h in hidden), int(n_out)]
    return [2 * widths[j] * widths[j + 1] for j in range(len(widths) - 1)]


def sac_update_flops(obs_dim: int = OBS_DIM, action_dim: int = ACTION_DIM, hidden=HIDDEN, batch: int = BATCH) -> int:
    """The matmul FLOPs of one SAC update (PackedSAC.update, per member), counted layer by layer.

    A Linear in -> out on a batch of B costs 2·in·out·B forward (a multiply and an add per
    weight and sample). Its backward costs as much again for the gradient of its weights and
    as much again for the gradient of its input, each only where it is needed: 2x forward
    for a layer that needs both, 1x for one that needs only one. With A and C the forward
    FLOPs per sample of the actor (obs -> hidden -> 2·d_a: loc and scale) and of one critic
    (obs + d_a -> hidden -> 1), and A', C' the same without their first layer:

      target y (no grad):  actor at s' (A), both target critics at (s', a') (2C)        A + 2C
      critic loss:         both critics at (s, a) (2C); backward: weight grads of
                           every layer (2C), input grads of all but the first, whose
                           input is the batch (2C')                                     4C + 2C'
      actor loss:          actor at s (A), both critics at (s, ã) with their weights
                           detached (2C); backward: input grads only through the
                           critics, down to ã (2C), then the actor's weight grads (A)
                           and input grads of all but its first layer (A')              2A + A' + 4C

      total per sample = 3A + A' + 10C + 2C',  x B.

    Biases, ReLUs, the tanh-Normal, the losses and Adam are elementwise: O(B·width + weights)
    each, under 1 % of the matmuls at the bench's sizes, left out. At obs 11, action 8,
    256 x 256, B = 256: A = 144,896, C = 141,312 per sample, 0.576 GFLOP per update.
    """
    actor = _layers(obs_dim, hidden, 2 * action_dim)
    critic = _layers(obs_dim + action_dim, hidden, 1)
    A, C = sum(actor), sum(critic)
    A_, C_ = A - actor[0], C - critic[0]
    return int(batch) * (3 * A + A_ + 10 * C + 2 * C_)


SAC_UPDATE_GFLOP = sac_update_flops() / 1e9


def update_gflop(hidden=HIDDEN, batch: int = BATCH, obs_dim: int = OBS_DIM, action_dim: int = ACTION_DIM) -> float:
    """GFLOP of one update at these sizes (SAC_UPDATE_GFLOP at the bench's)."""
    return sac_update_flops(obs_dim, action_dim, hidden, batch) / 1e9


def per_core_peak(peaks: dict | None, precision: str) -> float | None:
    """GFLOP/s per core of the matmul: the best of the peaks measured per thread (normally the
    1-thread one; a 2-thread peak measured while another process held a core would set no
    limit at all), None where none was measured."""
    rates = [rate / t for t, rate in (peaks or {}).get(precision, {}).items() if rate]
    return max(rates) if rates else None


def updates_limit(peaks: dict | None, precision: str, threads: int, gflop: float = SAC_UPDATE_GFLOP) -> float | None:
    """Learner-updates/s if all of them ran at the peak: peak per core x threads used / GFLOP per update."""
    core = per_core_peak(peaks, precision)
    return None if core is None else core * threads / gflop


def frame_limit(peaks: dict | None, precision: str, threads: int, env_core_ms: float,
                gflop: float = SAC_UPDATE_GFLOP) -> float | None:
    """Core-ms per learner-frame of the training loop if its update ran at the peak: the update's
    GFLOP / peak per core x 1000 (core-ms, however many threads share it), plus the env step's
    core-ms per learner-frame as measured. `threads` does not enter: a core-ms is a core-ms."""
    core = per_core_peak(peaks, precision)
    return None if core is None else gflop / core * 1e3 + env_core_ms
