"""SAC from TorchRL pieces (docs/experiment.md §7): the bench's reference learner; no training run uses it.

Runs train with the packed learner (muscoord/packed_sac.py). This is the learner of the
old TorchRL Collector loop, kept so `python -m runners.bench train` can time TorchRL's own
`SACLoss` beside it (and the old loop's checkpoints still have their maker).

Modelled on TorchRL's `sota-implementations/sac`: a tanh-squashed Gaussian actor
and twin Q critics, MLPs of `algo.hidden` (256 x 256 ReLU), `SACLoss` with automatic
entropy tuning (target entropy -d_a), `SoftUpdate` (τ = 0.005), Adam (lr 3e-4) for
actor, critics and α. The discount γ = 1 - c_ν/ν_c comes from the config.

Speed (one update per env frame, so on CPU the update is most of a run's time; measured
by `python -m runners.bench train`):

* `algo.fast_loss` (default false, TorchRL's own `SACLoss.forward`; true for ~1.5x faster
  updates on CPU): the losses of `SACLoss.forward` (v2) written on plain
  tensors over the very parameters `SACLoss` holds (actor, stacked twin critics, their
  targets, log α), with the noise drawn in the same order: same numbers to float
  rounding. It skips the TensorDict bookkeeping, the `to_module` swaps and functorch's
  vmap, about a third of an update on CPU. `SACLoss` still owns every parameter, so
  `state_dict` and checkpoints are unchanged; false runs `SACLoss.forward` itself.
* `algo.fused_adam` (default true): one fused Adam kernel per optimizer (CPU and CUDA)
  instead of a dozen small ops per parameter; same arithmetic.
* `algo.num_threads` (default null: runners.train gives each run cores / parallel jobs):
  torch intra-op threads, set process-wide. On an idle
  2-core machine 2 threads update ~15-20% faster, but when another process is busy on
  the cores (a second run, the tests) OpenMP's threads wait on each other and an update
  takes 10-40x longer; 1 never does.
* `algo.compile` (default false): `torch.compile` the loss, forward and backward (needs
  `fast_loss`; `algo.compile_mode` picks the mode). On CPU (torch 2.13) it compiles for
  15-30 s and is then slower than eager: inductor's fused ReLU kernels that store a
  bool mask for the backward take ~2 ms each here. Meant for CUDA.
* `algo.cudagraphs` (default false; CUDA only, ignored on CPU): capture the whole update,
  Adam steps (capturable) and target update included, in a CUDA graph with TorchRL's
  `CudaGraphModule`, as TorchRL's sota SAC does.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Callable

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.modules.distributions.utils import safetanh_noeps
from torchrl.objectives import SACLoss, SoftUpdate

from muscoord.packed_sac import LOSS_KEYS, critic_distance



@dataclass
class SAC:
    """Everything one SAC learner holds; `policy` is what acts in the env."""

    policy: ProbabilisticActor
    loss: SACLoss
    target_updater: SoftUpdate
    optimizers: dict[str, torch.optim.Optimizer]
    update: Callable | None = field(default=None, repr=False)  # batch -> dict; see make_sac

    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])  # copies into the same tensors
        for k, o in self.optimizers.items():
            o.load_state_dict(state["optimizers"][k])


def _opt(algo, key, default):
    return algo.get(key, default) if hasattr(algo, "get") else getattr(algo, key, default)


def make_sac(algo, *, obs_dim: int, action_dim: int, gamma: float, device) -> SAC:
    """Build the SAC learner for observations [obs_dim] and actions in [-1, 1]^action_dim."""
    device = torch.device(device)
    threads = _opt(algo, "num_threads", None)
    if threads:
        torch.set_num_threads(int(threads))  # process-wide: the env steps in C, unaffected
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
    # fused: one kernel per optimizer (CPU and CUDA); capturable: the step stays on the
    # device, which CUDA graphs need. Neither changes Adam's arithmetic.
    cudagraphs = bool(_opt(algo, "cudagraphs", False)) and device.type == "cuda"
    if cudagraphs:
        adam = dict(capturable=True)
    elif bool(_opt(algo, "fused_adam", True)):
        adam = dict(fused=True)
    else:
        adam = {}
    optimizers = {
        "actor": torch.optim.Adam(loss.actor_network_params.flatten_keys().values(), lr=lr, **adam),
        "qvalue": torch.optim.Adam(loss.qvalue_network_params.flatten_keys().values(), lr=lr, **adam),
        "alpha": torch.optim.Adam([loss.log_alpha], lr=lr, **adam),
    }
    sac = SAC(policy, loss, target_updater, optimizers)

    fast = bool(_opt(algo, "fast_loss", False))
    compute = _FastSACLoss(loss, actor_net, gamma=gamma, loss_function=str(algo.loss_function)) if fast \
        else _reference_losses(loss)
    if bool(_opt(algo, "compile", False)):
        if not fast:
            raise ValueError("algo.compile=true needs algo.fast_loss=true (SACLoss.forward does not compile cleanly)")
        mode = _opt(algo, "compile_mode", None) or None
        compute = torch.compile(compute, mode=mode, dynamic=False)
    sac.update = _make_update(sac, compute, cudagraphs=cudagraphs)
    return sac


def sac_update(sac: SAC, batch) -> dict[str, torch.Tensor]:
    """One gradient step on every part of SAC; returns detached losses, α and entropy."""
    return sac.update(batch)


# ---------------------------------------------------------------------------- the update
def _make_update(sac: SAC, compute, *, cudagraphs: bool):
    """loss(batch) -> sum of the three losses -> backward -> every Adam step -> soft target update.

    The three losses are computed from the same parameters, then all parts step: the
    order of TorchRL's sota SAC (and of SACLoss used as one module).
    """
    optimizers = list(sac.optimizers.values())
    updater = sac.target_updater

    def update(obs, action, reward, next_obs, done, terminated):
        out = compute(obs, action, reward, next_obs, done, terminated)
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        for opt in optimizers:
            opt.step()
        updater.step()
        return {k: out[k].detach() for k in LOSS_KEYS}

    if cudagraphs:
        from tensordict.nn import CudaGraphModule

        warnings.warn("algo.cudagraphs: TorchRL's CudaGraphModule is experimental; compare with "
                      "cudagraphs=false before trusting a run", UserWarning, stacklevel=3)
        update = CudaGraphModule(update, warmup=5)

    def step(batch):
        nxt = batch["next"]
        return update(batch["observation"], batch["action"], nxt["reward"], nxt["observation"],
                      nxt["done"], nxt["terminated"])

    return step


def _reference_losses(loss: SACLoss):
    """TorchRL's SACLoss.forward on the tensors, rebuilt into a TensorDict."""
    def compute(obs, action, reward, next_obs, done, terminated):
        td = TensorDict({"observation": obs, "action": action,
                         "next": {"observation": next_obs, "reward": reward, "done": done,
                                  "terminated": terminated}}, obs.shape[:-1])
        out = loss(td)
        return {k: out[k] for k in LOSS_KEYS}

    return compute


class _FastSACLoss:
    """SACLoss (v2, twin critics, delayed target critics, auto α) on plain tensors.

    Term by term what `SACLoss.forward` computes, on the parameters it holds:
      a', log π(a'|s')   drawn from the actor at s' (no grad)
      y       = r + γ (1 - terminated) min_i [Q̄_i(s', a') - α log π(a'|s')]
      loss_qvalue = mean_b Σ_i (Q_i(s, a) - y)²                   (loss_function l2)
      ã, log π(ã|s)      drawn from the actor at s (reparametrised)
      loss_actor  = mean_b [α log π(ã|s) - min_i Q_i(s, ã)]       (critic weights detached)
      loss_alpha  = mean_b [-log α (log π(ã|s) + H̄)], H̄ = -d_a   (log π detached)
    with α = exp(log α) detached, the tanh-Normal of TorchRL's TanhNormal (safe tanh,
    log-det 2(log 2 - u - softplus(-2u)); actions in [-1, 1], so no affine map), and the
    noise drawn in SACLoss's order (s' first, then s): the same numbers for the same seed.

    The parameter tensors are looked up once: `SAC.load_state_dict` copies into them.
    """

    def __init__(self, loss: SACLoss, actor_net: nn.Module, *, gamma: float, loss_function: str):
        if loss_function not in ("l2", "l1", "smooth_l1"):
            raise ValueError(f"loss_function {loss_function!r}: expected l2, l1 or smooth_l1")
        self.loss, self.gamma, self.loss_function = loss, float(gamma), loss_function
        self.target_entropy = float(loss.target_entropy)
        mlp, self.extract = actor_net  # MLP, NormalParamExtractor
        self.actor = self._linears(mlp)
        # the actor module's own parameters are the ones SACLoss (and its optimizer) train
        theirs = {p.data_ptr() for p in loss.actor_network_params.flatten_keys().values()}
        if {p.data_ptr() for layer in self.actor for p in layer} != theirs:
            raise RuntimeError("actor parameters are not shared with SACLoss; use algo.fast_loss=false")
        self.critics = self._stacked(loss.qvalue_network_params)
        self.critics_detached = [(w.detach(), b.detach()) for w, b in self.critics]
        self.targets = self._stacked(loss.target_qvalue_network_params)

    @staticmethod
    def _linears(mlp: nn.Module):
        mods = list(mlp)
        kinds = [type(m) for m in mods]
        if kinds[0::2] != [nn.Linear] * len(kinds[0::2]) or kinds[1::2] != [nn.ReLU] * len(kinds[1::2]):
            raise RuntimeError(f"fast_loss expects Linear/ReLU MLPs, got {kinds}")
        return [(m.weight, m.bias) for m in mods[0::2]]

    @staticmethod
    def _stacked(params):
        """[(W [n_q, out, in], b [n_q, out])] per layer of the stacked twin critics."""
        flat = params.flatten_keys()
        layers = sorted({k.rsplit(".", 1)[0] for k in flat.keys()}, key=lambda k: int(k.rsplit(".", 1)[1]))
        return [(flat[f"{k}.weight"], flat[f"{k}.bias"]) for k in layers]

    @staticmethod
    def _twin_q(layers, obs, action):
        """Q_i(s, a) of the stacked critics, [n_q, B]: one batched matmul per layer."""
        x = torch.cat([obs, action], -1)
        x = x.expand(layers[0][0].shape[0], *x.shape)
        last = len(layers) - 1
        for j, (w, b) in enumerate(layers):
            x = torch.baddbmm(b.unsqueeze(-2), x, w.transpose(-1, -2))
            if j < last:
                x = torch.relu(x)
        return x.squeeze(-1)

    def _sample(self, obs):
        """a ~ tanh-Normal(actor(s)) with its log-probability (pathwise gradients)."""
        x, last = obs, len(self.actor) - 1
        for j, (w, b) in enumerate(self.actor):
            x = F.linear(x, w, b)
            if j < last:
                x = torch.relu(x)
        loc, scale = self.extract(x)
        u = loc + torch.empty_like(loc).normal_() * scale
        log_normal = -((u - loc) ** 2) / (2 * scale ** 2) - scale.log() - math.log(math.sqrt(2 * math.pi))
        log_det = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
        return safetanh_noeps(u), (log_normal - log_det).sum(-1)

    def _distance(self, a, b):
        return critic_distance(a, b, self.loss_function)

    def __call__(self, obs, action, reward, next_obs, done, terminated):  # done: unused, as in SACLoss
        log_alpha = self.loss.log_alpha
        alpha = log_alpha.detach().exp()
        with torch.no_grad():
            next_action, next_log_prob = self._sample(next_obs)
            next_q = self._twin_q(self.targets, next_obs, next_action)
            next_v = (next_q - alpha * next_log_prob).min(0)[0]
            y = reward.squeeze(-1) + self.gamma * (~terminated.squeeze(-1)).float() * next_v
        q = self._twin_q(self.critics, obs, action)
        loss_qvalue = self._distance(q, y.expand_as(q)).sum(0).mean()

        new_action, log_prob = self._sample(obs)
        q_new = self._twin_q(self.critics_detached, obs, new_action)
        loss_actor = (alpha * log_prob - q_new.min(0)[0]).mean()
        log_prob = log_prob.detach()
        loss_alpha = (-log_alpha * (log_prob + self.target_entropy)).mean()
        return {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue, "loss_alpha": loss_alpha,
                "alpha": alpha, "entropy": -log_prob.mean()}
