"""SAC: the fast loss path equals TorchRL's SACLoss.forward, update for update."""

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from muscoord.bench.torchrl_sac import make_sac, sac_update
from muscoord.config import CONF_DIR


def learner(**overrides):
    algo = OmegaConf.load(CONF_DIR / "algo" / "sac.yaml")
    algo.gamma = 0.9
    algo.hidden = [64, 64]
    for key, value in overrides.items():
        algo[key] = value
    torch.manual_seed(0)
    return make_sac(algo, obs_dim=11, action_dim=8, gamma=0.9, device="cpu")


def batch(n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    terminated = torch.rand(n, 1, generator=g) < 0.2
    return TensorDict({
        "observation": torch.randn(n, 11, generator=g), "action": torch.rand(n, 8, generator=g) * 2 - 1,
        "next": {"observation": torch.randn(n, 11, generator=g), "reward": torch.randn(n, 1, generator=g),
                 "done": terminated.clone(), "terminated": terminated}}, [n])


def test_fast_loss_matches_torchrl_sacloss():
    ref, fast = learner(fast_loss=False), learner(fast_loss=True)
    batches = [batch(seed=s) for s in range(3)]
    for i in range(15):
        torch.manual_seed(100 + i)
        a = sac_update(ref, batches[i % 3])
        torch.manual_seed(100 + i)
        b = sac_update(fast, batches[i % 3])
        for key in a:
            assert torch.allclose(a[key], b[key], rtol=1e-4, atol=1e-5), (i, key, a[key], b[key])
    pa, pb = ref.state_dict()["loss"], fast.state_dict()["loss"]
    assert max(float((pa[k] - pb[k]).abs().max()) for k in pa) < 1e-5
    # and learning moved the parameters: the comparison is not between two frozen nets
    assert max(float((pa[k] - learner().state_dict()["loss"][k]).abs().max()) for k in pa) > 1e-3


def test_gamma_reaches_the_loss():
    sac = learner()
    assert abs(sac.loss.value_estimator.gamma - 0.9) < 1e-7
