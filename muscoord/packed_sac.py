"""K independent SAC learners in one process, their layers stacked (docs/experiment.md §7).

`PackedSAC` holds K = len(seeds) learners with the maths of TorchRL's
`SACLoss` v2 on plain tensors (`muscoord/bench/torchrl_sac.py` holds both for the bench): tanh-Normal actor, twin critics, delayed target critics,
automatic entropy tuning with target -d_a, soft target update τ, Adam lr for actor, critics
and log α). Every layer of every member is one slice of a stacked tensor:

  actor layer j   W [K, in, out],  b [K, out]      member k: row k
  critic layer j  W [2K, in, out], b [2K, out]     member k: rows 2k (Q_1), 2k + 1 (Q_2)
  log α           [K]

and a layer of all members is one `torch.baddbmm` (x [K, n, in] @ W + b; W is stored
[in, out], not nn.Linear's [out, in], so that its gradient is contiguous as the fused Adam
kernel needs). Members share no arithmetic: a batched
matmul multiplies each member's slice alone, each member's losses are reduced over its own
batch, and Adam is elementwise. So member k's numbers do not depend on the pack.

Adam: one call of the fused kernel (`torch.optim.adam.adam`, fused) per update, over the
members' slices of every tensor, each slice with its own step count, so members resumed at
different steps keep their own bias correction, and an inactive member (`set_active`) is
simply left out: its weights, moments and step do not move.

Random streams: each member draws from `torch.Generator`s seeded from its seed alone (one
per use, `STREAMS`): initial weights ("init", CPU, so a seed's weights are the same on every
device), warm-up actions ("warmup", CPU), policy noise when acting ("act") and in the
update ("update", on the device).

`muscoord.replay.PackedReplay` holds the K replay buffers in one storage [K, capacity, ...], each member's
rows sampled with its own generator ("replay").

Precision: "fp32", or "bf16" (the matmuls under `torch.autocast` in bfloat16, on CPU and
CUDA; weights, Adam state and losses stay float32).
"""

from __future__ import annotations

import math
from contextlib import nullcontext

import numpy as np
import torch
import torch.nn.functional as F
from torch.optim.adam import adam as adam_step  # functional Adam: one fused kernel over a list of tensors
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal
from torchrl.modules.distributions.utils import safetanh_noeps

from muscoord.config import check_choice
from muscoord.packing import check_seeds

PRECISIONS = ("fp32", "bf16")  # algo.precision resolved (muscoord.hardware.choose_precision)
LOSS_KEYS = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")  # PackedSAC.update's outputs
ACT_MODES = ("random", "stochastic", "deterministic")
STREAMS = ("init", "warmup", "act", "update", "replay")  # one generator per member and use
BATCH_KEYS = ("observation", "action", "reward", "next_observation", "terminated")
GRAPH_WARMUP = 3  # CUDA graphs: eager updates on a side stream before the capture
ADAM = dict(beta1=0.9, beta2=0.999, eps=1e-8, weight_decay=0.0)  # torch.optim.Adam's defaults


def critic_distance(a: torch.Tensor, b: torch.Tensor, loss_function: str) -> torch.Tensor:
    """Elementwise critic loss between Q and its target, as TorchRL SACLoss's `loss_function`: l2, l1, smooth_l1."""
    if loss_function == "l2":
        return (a - b) ** 2
    if loss_function == "l1":
        return (a - b).abs()
    return F.smooth_l1_loss(a, b, reduction="none")


def stream_seed(seed: int, stream: str) -> int:
    """The seed of one member's generator for `stream` (one of STREAMS): a function of the
    member's seed and the stream alone, distinct streams independent (numpy SeedSequence)."""
    check_choice("random stream", stream, STREAMS)
    words = np.random.SeedSequence([int(seed), STREAMS.index(stream)]).generate_state(2, np.uint32)
    return int(words[0]) << 32 | int(words[1])


def member_generator(seed: int, stream: str, device="cpu") -> torch.Generator:
    return torch.Generator(device=torch.device(device)).manual_seed(stream_seed(seed, stream))


def _get(algo, key, default):
    return algo.get(key, default) if hasattr(algo, "get") else getattr(algo, key, default)


def _linear_init(shape_out: int, shape_in: int, generator: torch.Generator):
    """nn.Linear's default initialisation (weight and bias ~ U(±1/sqrt(in))) from `generator`:
    (W [in, out], b [out]), W drawn as nn.Linear's [out, in] and transposed."""
    bound = 1.0 / math.sqrt(shape_in)
    w = torch.rand(shape_out, shape_in, generator=generator) * (2 * bound) - bound
    b = torch.rand(shape_out, generator=generator) * (2 * bound) - bound
    return w.T.contiguous(), b


class PackedSAC:
    """K SAC learners for observations [obs_dim] and actions in [-1, 1]^action_dim.

    Inputs and outputs carry the member axis first: observations [K, n, obs_dim], a batch
    [K, B, ...], losses [K].
    """

    def __init__(self, algo, *, seeds, obs_dim: int, action_dim: int, gamma: float, device="cpu",
                 precision: str | None = None, cuda_graphs: bool | None = None):
        self.seeds = check_seeds(seeds)
        precision = str(_get(algo, "precision", "fp32") if precision is None else precision)
        check_choice("precision", precision, PRECISIONS)
        loss_function = str(_get(algo, "loss_function", "l2"))
        check_choice("loss_function", loss_function, ("l2", "l1", "smooth_l1"))
        self.precision, self.loss_function = precision, loss_function
        self.device = torch.device(device)
        self.obs_dim, self.action_dim = int(obs_dim), int(action_dim)
        self.hidden = [int(h) for h in algo.hidden]
        self.gamma, self.tau, self.lr = float(gamma), float(algo.tau), float(algo.lr)
        self.target_entropy = -float(action_dim)  # "auto": -d_a
        self.K = K = len(self.seeds)
        self.generators = {s: [member_generator(seed, s, self.device if s in ("act", "update") else "cpu")
                               for seed in self.seeds] for s in ("init", "warmup", "act", "update")}
        self.extract = NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4)

        # initial weights, member by member from its own "init" stream: actor, then Q_1, Q_2
        actor_sizes = self._sizes(obs_dim, 2 * action_dim)
        critic_sizes = self._sizes(obs_dim + action_dim, 1)
        actor = [[] for _ in actor_sizes]
        critic = [[] for _ in critic_sizes]
        for g in self.generators["init"]:
            for j, (o, i) in enumerate(actor_sizes):
                actor[j].append(_linear_init(o, i, g))
            for _twin in range(2):
                for j, (o, i) in enumerate(critic_sizes):
                    critic[j].append(_linear_init(o, i, g))

        def stacked(layers):
            return [tuple(nn.Parameter(torch.stack(t).to(self.device)) for t in zip(*layer)) for layer in layers]

        self.actor = stacked(actor)  # [(W [K, in, out], b [K, out])]
        self.critic = stacked(critic)  # [(W [2K, in, out], b [2K, out])]
        self.target = [tuple(t.detach().clone() for t in layer) for layer in self.critic]
        alpha_init = float(_get(algo, "alpha_init", 1.0))
        self.log_alpha = nn.Parameter(torch.full((K,), math.log(alpha_init), device=self.device))

        # every trained tensor, its name and its rows per member (critics: two)
        self.names, self.params, self.rows = [], [], []
        for part, layers, rows in (("actor", self.actor, 1), ("critic", self.critic, 2)):
            for j, (w, b) in enumerate(layers):
                self.names += [f"{part}.{2 * j}.weight", f"{part}.{2 * j}.bias"]
                self.params += [w, b]
                self.rows += [rows, rows]
        self.critic_names = [n for n in self.names if n.startswith("critic.")]  # the targets' names too
        self.names.append("log_alpha")
        self.params.append(self.log_alpha)
        self.rows.append(1)
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        self.steps = torch.zeros(K, len(self.params), device=self.device)  # Adam's step, per member and tensor
        # per member: views of its slice of every tensor, for the fused Adam call
        self._member = [
            {
                "params": [self._slice(p.detach(), r, k) for p, r in zip(self.params, self.rows)],
                "exp_avg": [self._slice(m, r, k) for m, r in zip(self.exp_avg, self.rows)],
                "exp_avg_sq": [self._slice(v, r, k) for v, r in zip(self.exp_avg_sq, self.rows)],
                "steps": list(self.steps[k].unbind(0)),
                "critic": [self._slice(p.detach(), 2, k) for layer in self.critic for p in layer],
                "target": [self._slice(p, 2, k) for layer in self.target for p in layer],
            }
            for k in range(K)
        ]
        self.active = [True] * K
        # CUDA graphs (algo.cuda_graphs, default on): the update on static buffers, then replayed
        cuda_graphs = bool(_get(algo, "cuda_graphs", True) if cuda_graphs is None else cuda_graphs)
        self.static = self.device.type == "cuda" and cuda_graphs
        self._static, self._graph, self._static_calls = None, None, 0

    # ------------------------------------------------------------------ structure
    def _sizes(self, n_in: int, n_out: int) -> list[tuple[int, int]]:
        widths = [n_in, *self.hidden, n_out]
        return [(widths[j + 1], widths[j]) for j in range(len(widths) - 1)]

    @staticmethod
    def _slice(t: torch.Tensor, rows: int, k: int) -> torch.Tensor:
        return t[rows * k: rows * (k + 1)]

    def _autocast(self):
        if self.precision == "bf16":  # no cast cache under a CUDA graph (its casts are replayed, not cached)
            return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, cache_enabled=not self.static)
        return nullcontext()

    @staticmethod
    def _mlp(layers, x: torch.Tensor) -> torch.Tensor:
        """The stacked MLP on x [M, n, in] -> [M, n, out] float32: one baddbmm per layer."""
        last = len(layers) - 1
        for j, (w, b) in enumerate(layers):
            x = torch.baddbmm(b.unsqueeze(-2), x, w)
            if j < last:
                x = x.relu_()  # in place on baddbmm's output (its backward needs only the inputs): ~5 % faster
        return x.float()

    def _loc_scale(self, obs: torch.Tensor):
        """The actor's tanh-Normal parameters at obs [K, n, obs_dim]: loc, scale [K, n, d_a]."""
        loc, scale = self.extract(self._mlp(self.actor, obs))
        return loc, scale

    def _noise(self, stream: str, n: int) -> torch.Tensor:
        """Standard normal noise [K, n, d_a], member k's from its own generator."""
        return torch.stack([torch.randn(n, self.action_dim, generator=g, device=self.device)
                            for g in self.generators[stream]])

    def _sample(self, obs: torch.Tensor, noise: torch.Tensor):
        """a = tanh(loc + scale ε) and log π(a|s) [K, n] (TorchRL's TanhNormal, pathwise)."""
        loc, scale = self._loc_scale(obs)
        u = loc + noise * scale
        log_normal = -(noise ** 2) / 2 - scale.log() - math.log(math.sqrt(2 * math.pi))
        log_det = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
        return safetanh_noeps(u), (log_normal - log_det).sum(-1)

    def _twin_q(self, layers, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_1, Q_2 of every member at (obs [K, B, obs], action [K, B, d_a]): [K, 2, B]."""
        x = torch.cat([obs, action], -1)
        K, B, n_in = x.shape
        x = x.unsqueeze(1).expand(K, 2, B, n_in).reshape(2 * K, B, n_in)
        return self._mlp(layers, x).view(K, 2, B)

    def _distance(self, a, b):
        return critic_distance(a, b, self.loss_function)

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, obs: torch.Tensor, mode: str = "stochastic") -> torch.Tensor:
        """Actions [K, n, d_a] in [-1, 1] for observations [K, n, obs_dim].

        mode "random": uniform (the warm-up), from each member's "warmup" generator (CPU);
        "stochastic": a ~ tanh-Normal(actor(s)), noise from its "act" generator;
        "deterministic": tanh of the Normal's mean (as TorchRL's DETERMINISTIC).
        """
        check_choice("act mode", mode, ACT_MODES)
        self._check_leading(obs, "obs", self.obs_dim)
        n = obs.shape[1]
        if mode == "random":
            a = torch.stack([torch.rand(n, self.action_dim, generator=g) for g in self.generators["warmup"]])
            return (a * 2 - 1).to(self.device)
        with self._autocast():
            loc, scale = self._loc_scale(obs)
        if mode == "deterministic":
            return safetanh_noeps(loc)
        return safetanh_noeps(loc + self._noise("act", n) * scale)

    # ------------------------------------------------------------------ learning
    def losses(self, batch, noise_next: torch.Tensor, noise: torch.Tensor) -> dict[str, torch.Tensor]:
        """The three SAC losses of every member [K] (with the graph), α and entropy [K],
        given the policy noise at s' and at s ([K, B, d_a] each). As `_FastSACLoss`:

          y           = r + γ (1 - terminated) min_i [Q̄_i(s', a') - α log π(a'|s')]
          loss_qvalue = mean_b Σ_i (Q_i(s, a) - y)²
          loss_actor  = mean_b [α log π(ã|s) - min_i Q_i(s, ã)]   (critic weights detached)
          loss_alpha  = mean_b [-log α (log π(ã|s) + H̄)], H̄ = -d_a
        """
        obs, action, reward, next_obs, terminated = (batch[key] for key in BATCH_KEYS)
        alpha = self.log_alpha.detach().exp()  # [K]
        with self._autocast():
            with torch.no_grad():
                next_action, next_log_prob = self._sample(next_obs, noise_next)
                next_q = self._twin_q(self.target, next_obs, next_action)  # [K, 2, B]
                next_v = (next_q - (alpha[:, None] * next_log_prob).unsqueeze(1)).min(1)[0]  # [K, B]
                alive = 1.0 - terminated.squeeze(-1).float()
                y = reward.squeeze(-1) + self.gamma * alive * next_v
            q = self._twin_q(self.critic, obs, action)
            loss_qvalue = self._distance(q, y.unsqueeze(1).expand_as(q)).sum(1).mean(-1)
            new_action, log_prob = self._sample(obs, noise)
            detached = [(w.detach(), b.detach()) for w, b in self.critic]
            q_new = self._twin_q(detached, obs, new_action)
        loss_actor = (alpha[:, None] * log_prob - q_new.min(1)[0]).mean(-1)
        log_prob = log_prob.detach()
        loss_alpha = (-self.log_alpha[:, None] * (log_prob + self.target_entropy)).mean(-1)
        return {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue, "loss_alpha": loss_alpha,
                "alpha": alpha, "entropy": -log_prob.mean(-1)}

    def update(self, batch) -> dict[str, torch.Tensor]:
        """One gradient step of every active member on `batch` (keys BATCH_KEYS, [K, B, ...]):
        the three losses from the same parameters, one Adam step of actor, critics and log α,
        then the soft target update. Returns the detached losses, α and entropy, each [K]
        (inactive members' too, computed but not applied).

        With `static` (on CUDA with algo.cuda_graphs: the default there) and every member
        active, the step runs on static buffers (`_static_update`), replayed as one CUDA graph
        after its warm-up; otherwise eagerly. Both run the same kernels on the same numbers."""
        for key in BATCH_KEYS:
            if key not in batch:
                raise KeyError(f"update: batch has no {key!r}; needs {', '.join(BATCH_KEYS)}")
        B = batch["observation"].shape[1]
        noise_next = self._noise("update", B)  # s' first, then s: SACLoss's order
        noise = self._noise("update", B)
        if self.static and all(self.active):
            return self._static_update(batch, noise_next, noise)
        return self._eager_update(batch, noise_next, noise)

    def _eager_update(self, batch, noise_next: torch.Tensor, noise: torch.Tensor) -> dict[str, torch.Tensor]:
        out = self.losses(batch, noise_next, noise)
        total = (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).sum()
        grads = torch.autograd.grad(total, self.params)
        self._adam_and_targets(grads)
        return {k: out[k].detach() for k in LOSS_KEYS}

    # ------------------------------------------------------------------ static buffers, CUDA graphs
    def _static_update(self, batch, noise_next: torch.Tensor, noise: torch.Tensor) -> dict[str, torch.Tensor]:
        """The update on fixed buffers: the batch and noise copied in, `_run_static` (what the
        graph holds), the outputs cloned out. On CUDA the first GRAPH_WARMUP calls run it on a
        side stream (real updates: cuBLAS and the allocator settle), the next captures it as a
        CUDA graph and every call from then on replays it: one launch, no host sync (the fused
        Adam reads its steps on the device). On CPU (`static` set by hand: the tests) it runs
        eagerly, the same code on the same numbers."""
        B = batch["observation"].shape[1]
        if self._static is None or self._static["observation"].shape[1] != B:
            self._static = {key: torch.empty_like(batch[key]) for key in BATCH_KEYS}
            self._static.update(noise_next=torch.empty_like(noise_next), noise=torch.empty_like(noise), out={})
            self._graph, self._static_calls = None, 0
        st = self._static
        for key in BATCH_KEYS:
            st[key].copy_(batch[key])
        st["noise_next"].copy_(noise_next)
        st["noise"].copy_(noise)
        if self.device.type != "cuda":
            self._run_static()
        elif self._graph is not None:
            self._graph.replay()
        elif self._static_calls < GRAPH_WARMUP:
            side = torch.cuda.Stream(self.device)
            side.wait_stream(torch.cuda.current_stream(self.device))
            with torch.cuda.stream(side):
                self._run_static()
            torch.cuda.current_stream(self.device).wait_stream(side)
        else:
            graph = torch.cuda.CUDAGraph()
            with torch.cuda.graph(graph):  # records the kernels, runs none of them
                self._run_static()
            self._graph = graph
            graph.replay()  # this call's update
        self._static_calls += 1
        return {k: st["out"][k].clone() for k in LOSS_KEYS}

    def _run_static(self) -> None:
        st = self._static
        out = self._eager_update({key: st[key] for key in BATCH_KEYS}, st["noise_next"], st["noise"])
        for k in LOSS_KEYS:
            if k in st["out"]:
                st["out"][k].copy_(out[k])
            else:  # the first call (not captured): the output buffers
                st["out"][k] = out[k].clone()

    @torch.no_grad()
    def _adam_and_targets(self, grads) -> None:
        members = [k for k in range(self.K) if self.active[k]]
        if not members:
            return
        params, exp_avg, exp_avg_sq, steps, g = [], [], [], [], []
        for k in members:
            m = self._member[k]
            params += m["params"]
            exp_avg += m["exp_avg"]
            exp_avg_sq += m["exp_avg_sq"]
            steps += m["steps"]
            g += [self._slice(grad, r, k).contiguous() for grad, r in zip(grads, self.rows)]  # no copy: contiguous
        adam_step(params, g, exp_avg, exp_avg_sq, [], steps, fused=True, amsgrad=False,
                              maximize=False, lr=self.lr, **ADAM)
        if len(members) == self.K:  # the whole stacked tensors
            critic = [p.detach() for layer in self.critic for p in layer]
            target = [t for layer in self.target for t in layer]
        else:
            critic = [t for k in members for t in self._member[k]["critic"]]
            target = [t for k in members for t in self._member[k]["target"]]
        torch._foreach_lerp_(target, critic, self.tau)  # θ̄ <- θ̄ + τ (θ - θ̄)

    def set_active(self, mask) -> None:
        """Which members learn ([K] bools): an inactive member (its run stopped, e.g. on a
        non-finite loss) is still computed but its weights, targets, Adam state and step stay."""
        mask = [bool(m) for m in torch.as_tensor(mask).reshape(-1).tolist()]
        if len(mask) != self.K:
            raise ValueError(f"set_active: mask of {len(mask)} values for a pack of {self.K} members")
        self.active = mask

    def step_count(self, k: int) -> int:
        """Adam steps member k has taken."""
        return int(self.steps[k, 0])

    def _check_leading(self, x: torch.Tensor, what: str, last: int) -> None:
        if x.dim() != 3 or x.shape[0] != self.K or x.shape[-1] != last:
            raise ValueError(f"{what} of shape {tuple(x.shape)}: expected [K={self.K}, n, {last}]")

    # ------------------------------------------------------------------ one member
    def member_state(self, k: int) -> dict:
        """Everything of member k (CPU copies): its seed, sizes, weights, target critics,
        log α, Adam moments and step, and its generators' states."""
        m = self._member[k]
        return {
            "seed": self.seeds[k],
            "sizes": {"obs_dim": self.obs_dim, "action_dim": self.action_dim, "hidden": list(self.hidden)},
            "params": {n: p.clone().cpu() for n, p in zip(self.names, m["params"])},
            "target": {n: t.clone().cpu() for n, t in zip(self.critic_names, m["target"])},
            "exp_avg": {n: t.clone().cpu() for n, t in zip(self.names, m["exp_avg"])},
            "exp_avg_sq": {n: t.clone().cpu() for n, t in zip(self.names, m["exp_avg_sq"])},
            "step": self.step_count(k),
            "generators": {s: gens[k].get_state() for s, gens in self.generators.items()},
        }

    @torch.no_grad()
    def load_member_state(self, k: int, state: dict) -> None:
        """Put a `member_state` into slot k (of this or another pack; the slot's seed must match)."""
        if state["seed"] != self.seeds[k]:
            raise ValueError(f"load_member_state: state of seed {state['seed']} into member {k}, "
                             f"which is seed {self.seeds[k]}")
        sizes = {"obs_dim": self.obs_dim, "action_dim": self.action_dim, "hidden": list(self.hidden)}
        if state["sizes"] != sizes:
            raise ValueError(f"load_member_state: state of sizes {state['sizes']}, this pack has {sizes}")
        m = self._member[k]
        for part in ("params", "exp_avg", "exp_avg_sq"):
            for name, t in zip(self.names, m[part]):
                t.copy_(state[part][name])
        for name, t in zip(self.critic_names, m["target"]):
            t.copy_(state["target"][name])
        self.steps[k] = float(state["step"])
        for s, gens in self.generators.items():
            gens[k].set_state(state["generators"][s])

    def member_policy(self, k: int) -> ProbabilisticActor:
        """A TorchRL policy of member k's actor (a copy of its weights now), of the TorchRL SACLoss learner's
        structure: reads "observation" [n, obs_dim], writes "action" (deterministic under
        ExplorationType.DETERMINISTIC), usable by `muscoord.evaluation.evaluate`."""
        policy, mlp = make_policy(self.obs_dim, self.action_dim, self.hidden, self.device)
        linears = [mlp[i] for i in range(0, len(mlp), 2)]
        with torch.no_grad():
            for lin, (w, b) in zip(linears, self.actor):
                lin.weight.copy_(w[k].T)
                lin.bias.copy_(b[k])
        return policy


def make_policy(obs_dim: int, action_dim: int, hidden, device="cpu"):
    """(policy, its MLP): the actor of TorchRL's SAC (`bench/torchrl_sac.make_sac`; the old loop's checkpoints), MLP -> NormalParamExtractor ->
    TanhNormal on [-1, 1]^action_dim."""
    mlp = MLP(in_features=obs_dim, out_features=2 * action_dim, num_cells=[int(h) for h in hidden],
              activation_class=nn.ReLU, device=device)
    actor_net = nn.Sequential(mlp, NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4))
    spec = Bounded(-1.0, 1.0, shape=(action_dim,), device=device)
    policy = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], spec=spec, distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high}, return_log_prob=False)
    return policy, mlp
