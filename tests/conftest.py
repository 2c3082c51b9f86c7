"""Shared helpers for the tests: the experiment's numbers (docs/experiment.md) restated apart from
the library, and a tiny training run."""

import math
import os

import numpy as np
import pytest
import torch

# Under pytest-xdist (`-n auto`, the README's command) the workers share the cores: each
# worker's torch gets its share of them, so that N workers do not run N x cores threads.
if os.environ.get("PYTEST_XDIST_WORKER_COUNT"):
    torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"])))

# experiment §4 ranges, rad, restated here so the tests do not read them from the code under test.
SPEC_THETA_EQ = {
    "hip": (-math.pi / 3, 2 * math.pi / 3),
    "knee": (-17 * math.pi / 18, 0.0),
    "ankle": (-math.pi / 3, math.pi / 3),
}
SPEC_JOINTS = {
    "monoped": ["hip", "knee", "ankle"],
    "biped": ["hip", "knee", "hip", "knee"],
}
SPEC_K_MAX = 1500.0
SPEC_C_KD = 0.02
SPEC_ACTION_DIM = {
    ("monoped", "fi"): 3, ("monoped", "mo"): 6, ("monoped", "mc"): 8,
    ("biped", "fi"): 4, ("biped", "mo"): 8, ("biped", "mc"): 10,
}
MONOPED_CONDITIONS = ["nominal", "delayed", "partial", "delayed_partial", "substituted"]
BIPED_CONDITIONS = ["nominal", "substituted"]

# A real training run in seconds: tiny nets, a short warm-up, 200 frames, one final episode.
TINY_RUN = ["logger=none", "progress=false", "total_frames=200", "algo.warmup_frames=100", "algo.hidden=[32,32]",
            "algo.batch_size=32", "eval.interval=200", "eval.episodes=1", "eval.final_episodes=1",
            "eval.final_stochastic=false"]


def train_tiny_run(run_dir, overrides=()):
    """Train the default config with TINY_RUN and `overrides` (later ones win) into `run_dir`."""
    from hydra import compose, initialize_config_dir

    from muscoord import train
    from muscoord.config import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=TINY_RUN + list(overrides))
    train.run_one(cfg, run_dir)
    return run_dir


def spec_decode(task: str, kind: str, action: np.ndarray, fixed_k: float = 300.0):
    """experiment §4 maps: normalized action [d_a] -> (θ_eq [n_j] rad, k_mono [n_j], k_bi [n_bi])."""
    joints = SPEC_JOINTS[task]
    nj = len(joints)
    lo = np.array([SPEC_THETA_EQ[j][0] for j in joints])
    hi = np.array([SPEC_THETA_EQ[j][1] for j in joints])
    a = np.clip(np.asarray(action, dtype=np.float64), -1, 1)
    theta_eq = lo + (a[:nj] + 1) / 2 * (hi - lo)
    n_bi = 2
    if kind == "fi":
        k_mono = np.full(nj, fixed_k)
    else:
        k_mono = (a[nj : 2 * nj] + 1) / 2 * SPEC_K_MAX
    k_bi = (a[2 * nj : 2 * nj + n_bi] + 1) / 2 * SPEC_K_MAX if kind == "mc" else np.zeros(n_bi)
    return theta_eq, k_mono, k_bi


def spec_stiffness_matrix(task: str, k_mono, k_bi) -> np.ndarray:
    """K of experiment §3, written out: diag(k) plus the biarticular blocks."""
    K = np.diag(np.asarray(k_mono, dtype=np.float64))
    if task == "monoped":
        k12, k23 = k_bi
        K += np.array([[k12, k12, 0], [k12, k12 + k23, k23], [0, k23, k23]])
    else:
        kl, kr = k_bi
        K[:2, :2] += np.array([[kl, kl], [kl, kl]])
        K[2:, 2:] += np.array([[kr, kr], [kr, kr]])
    return K


@pytest.fixture
def torch_seed():
    torch.manual_seed(0)
    return torch.Generator().manual_seed(0)


@pytest.fixture
def one_torch_thread():
    """One torch thread for the test (small updates on a busy 2-core machine: two OpenMP threads
    wait on each other), the count restored after it. Use: pytestmark = usefixtures("one_torch_thread")."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
