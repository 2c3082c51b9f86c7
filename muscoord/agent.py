"""SAC from TorchRL pieces (SPEC §7): networks, loss, target updater, optimizers.

Modelled on TorchRL's `sota-implementations/sac`: a tanh-squashed Gaussian actor
and twin Q critics, MLPs of `algo.hidden` (256 x 256 ReLU), `SACLoss` with automatic
entropy tuning (target entropy -d_a), `SoftUpdate` (τ = 0.005), Adam (lr 3e-4) for
actor, critics and α. The discount γ = 1 - c_ν/ν_c comes from the config.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate


@dataclass
class SAC:
    """Everything one SAC learner holds; `policy` is what acts in the env."""

    policy: ProbabilisticActor
    loss: SACLoss
    target_updater: SoftUpdate
    optimizers: dict[str, torch.optim.Optimizer]

    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        for k, o in self.optimizers.items():
            o.load_state_dict(state["optimizers"][k])


def make_sac(algo, *, obs_dim: int, action_dim: int, gamma: float, device) -> SAC:
    """Build the SAC learner for observations [obs_dim] and actions in [-1, 1]^action_dim."""
    hidden = [int(h) for h in algo.hidden]
    actor_net = nn.Sequential(
        MLP(in_features=obs_dim, out_features=2 * action_dim, num_cells=hidden,
            activation_class=nn.ReLU, device=device),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    )
    action_spec = Bounded(-1.0, 1.0, shape=(action_dim,), device=device)
    policy = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=False,
    )
    qvalue = ValueOperator(
        MLP(in_features=obs_dim + action_dim, out_features=1, num_cells=hidden,
            activation_class=nn.ReLU, device=device),
        in_keys=["observation", "action"],
    )
    loss = SACLoss(
        actor_network=policy,
        qvalue_network=qvalue,
        num_qvalue_nets=2,
        loss_function=str(algo.loss_function),
        alpha_init=float(algo.alpha_init),
        target_entropy="auto",  # -d_a
        delay_qvalue=True,
        action_spec=action_spec,
    )
    loss.make_value_estimator(gamma=gamma)
    target_updater = SoftUpdate(loss, tau=float(algo.tau))
    lr = float(algo.lr)
    fused = dict(fused=True) if torch.device(device).type == "cuda" else {}
    optimizers = {
        "actor": torch.optim.Adam(loss.actor_network_params.flatten_keys().values(), lr=lr, **fused),
        "qvalue": torch.optim.Adam(loss.qvalue_network_params.flatten_keys().values(), lr=lr, **fused),
        "alpha": torch.optim.Adam([loss.log_alpha], lr=lr),
    }
    return SAC(policy, loss, target_updater, optimizers)


def sac_update(sac: SAC, batch) -> dict[str, float]:
    """One gradient step on every part of SAC; returns the losses and α as floats."""
    out = sac.loss(batch)
    losses = {k: out[f"loss_{k}"] for k in ("actor", "qvalue", "alpha")}
    for opt in sac.optimizers.values():
        opt.zero_grad(set_to_none=True)
    sum(losses.values()).backward()
    for opt in sac.optimizers.values():
        opt.step()
    sac.target_updater.step()
    result = {f"loss_{k}": v.detach() for k, v in losses.items()}
    result["alpha"] = out["alpha"].detach()
    result["entropy"] = out["entropy"].detach()
    return result
