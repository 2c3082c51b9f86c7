"""Muscle pairs: which joints each spans, and the impedance they put on the joints (docs/experiment.md §3).

Each pair p is a spring-damper of stiffness k_p (Nm/rad) and damping
d_p = sqrt(c_kd k_p) (Nms/rad) acting on the sum of the angles it spans. With the
incidence matrix A [n_pairs, n_joints] (A[p, j] = 1 when pair p spans joint j),
    τ = -Aᵀ diag(k) A (θ - θ_eq) - Aᵀ diag(d) A θ̇,
so K = Aᵀ diag(k) A is diag(k_1..k_n) plus, for the monoped,
[[k12, k12, 0], [k12, k12+k23, k23], [0, k23, k23]]; D has the same structure.
In MuJoCo each pair is a position servo (kp = k, kv = d) on its joint or on a fixed
tendon with coefficient 1 on both joints, whose control is A θ_eq.
"""

from __future__ import annotations

import numpy as np


def incidence_matrix(pairs, n_joints: int) -> np.ndarray:
    """A [n_pairs, n_joints]: 1 where a pair spans a joint."""
    a = np.zeros((len(pairs), n_joints))
    for p, joints in enumerate(pairs):
        a[p, list(joints)] = 1.0
    return a


def damping(stiffness, c_kd: float, out: np.ndarray | None = None):
    """d = sqrt(c_kd k), Nms/rad, elementwise; k in Nm/rad (>= 0); written into `out`
    (an array of k's shape) when given, as the control step does."""
    if out is None:
        return np.sqrt(c_kd * np.asarray(stiffness))
    np.multiply(c_kd, stiffness, out=out)
    return np.sqrt(out, out=out)


def joint_matrix(pair_values, incidence: np.ndarray) -> np.ndarray:
    """Aᵀ diag(v) A: [..., n_joints, n_joints] from per-pair values [..., n_pairs]."""
    v = np.asarray(pair_values)
    return np.einsum("pi,...p,pj->...ij", incidence, v, incidence)
