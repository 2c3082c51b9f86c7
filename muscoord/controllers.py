"""Controllers FI-k, MO, MC: the policy's normalized action as an impedance command (docs/experiment.md §4).

`ImpedanceController` is a TorchRL transform whose inverse maps the policy's
`action` in [-1, 1]^d_a onto the base env's physical `command`
[θ_eq per joint (rad), k per muscle pair (Nm/rad)]:

| kind | action layout                                   | monoped d_a | biped d_a |
|------|-------------------------------------------------|-------------|-----------|
| fi   | [θ_eq per joint]; every joint k fixed, no pairs | 3           | 4         |
| mo   | [θ_eq per joint, k per joint]                   | 6           | 8         |
| mc   | [θ_eq per joint, k per joint, k per bi pair]    | 8           | 10        |

Maps are linear from [-1, 1]: θ_eq onto the task's range per joint, each variable k
onto [0, k_max]. Actions outside [-1, 1] are clipped to it, as a bounded action space
implies; a wrong shape or a NaN raises. An action of another int or float dtype is cast
to float32 (what the observation transforms then see too); bool and complex raise.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torchrl.data import Bounded
from torchrl.envs.transforms import Transform

from muscoord.config import ConfigError, check_choice

CONTROLLER_KINDS = ("fi", "mo", "mc")


def float_action(action: torch.Tensor) -> torch.Tensor:
    """An action of another real dtype (int, float64, ...) as float32; ValueError naming the
    dtype for bool and complex actions."""
    if action.dtype is torch.bool or action.is_complex():
        raise ValueError(
            f"action of dtype {action.dtype}; expected real numbers in [-1, 1] "
            "(float32, or any int or float dtype, which is cast to float32)"
        )
    return action.to(torch.float32)


class ImpedanceController(Transform):
    """Decode a normalized action [*B, d_a] into the physical command [*B, n_joints + n_pairs].

    Args:
        kind: "fi", "mo" or "mc".
        theta_eq_range: [n_joints, 2] equilibrium-angle bounds, rad.
        n_biarticular: number of biarticular pairs of the body.
        k_max: top of each variable stiffness, Nm/rad.
        stiffness: FI only, the fixed monoarticular stiffness, 0 < k <= fixed_k_max.
        fixed_k_max: the largest FI stiffness allowed, Nm/rad.
    """

    def __init__(
        self,
        kind: str,
        theta_eq_range,
        n_biarticular: int,
        *,
        k_max: float,
        stiffness: float | None = None,
        fixed_k_max: float = 1800.0,
    ):
        check_choice("controller", kind, CONTROLLER_KINDS)
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=["command"], out_keys_inv=["action"])
        rng = torch.as_tensor(np.asarray(theta_eq_range, dtype=np.float64), dtype=torch.float32)
        self.register_buffer("theta_low", rng[:, 0].clone())
        self.register_buffer("theta_span", (rng[:, 1] - rng[:, 0]).clone())
        self.kind = kind
        self.n_joints = rng.shape[0]
        self.n_biarticular = int(n_biarticular)
        self.k_max = float(k_max)
        if kind == "fi":
            try:  # a number (not a bool, not text such as controller.stiffness=abc)
                ok = not isinstance(stiffness, bool) and np.isfinite(float(stiffness))
            except (TypeError, ValueError):
                ok = False
            if not ok or not 0 < float(stiffness) <= fixed_k_max:
                raise ConfigError(
                    f"controller.stiffness {stiffness!r} Nm/rad is out of range; FI-k allows "
                    f"0 < k <= {fixed_k_max:g} (the study uses 200, 300, 600, 900)"
                )
            self.stiffness = float(stiffness)
        else:
            self.stiffness = None
        weight, bias = self._affine()
        self.register_buffer("weight_t", weight.T.contiguous())  # [n_cmd, d_a], as F.linear takes it
        self.register_buffer("bias", bias)

    @functools.cached_property
    def action_dim(self) -> int:
        """d_a: n_joints (fi), 2 n_joints (mo), 2 n_joints + n_biarticular (mc)."""
        nj = self.n_joints
        return {"fi": nj, "mo": 2 * nj, "mc": 2 * nj + self.n_biarticular}[self.kind]

    @property
    def name(self) -> str:
        """Display name: MC, MO or FI<k>."""
        return f"FI{self.stiffness:g}" if self.kind == "fi" else self.kind.upper()

    def _affine(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(W [d_a, n_joints + n_pairs], b): command = clip(a) @ W + b, the maps above."""
        nj, nb = self.n_joints, self.n_biarticular
        n_cmd = 2 * nj + nb
        w = torch.zeros(self.action_dim, n_cmd)
        b = torch.zeros(n_cmd)
        idx = torch.arange(nj)
        w[idx, idx] = self.theta_span / 2  # θ_eq = low + (a + 1)/2 span
        b[:nj] = self.theta_low + self.theta_span / 2
        if self.kind == "fi":
            b[nj : 2 * nj] = self.stiffness
        else:
            n_var = nj + (nb if self.kind == "mc" else 0)  # variable stiffnesses
            var = torch.arange(n_var)
            w[nj + var, nj + var] = self.k_max / 2  # k = (a + 1)/2 k_max
            b[nj : nj + n_var] = self.k_max / 2
        return w, b

    def decode(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """θ_eq [*B, n_joints] (rad) and k per pair [*B, n_joints + n_biarticular] (Nm/rad)."""
        command = self._decode(action)
        return command[..., : self.n_joints], command[..., self.n_joints :]

    def _decode(self, action: torch.Tensor) -> torch.Tensor:
        # buffers read from _buffers: nn.Module.__getattr__ costs microseconds per step
        w_t, b = self._buffers["weight_t"], self._buffers["bias"]
        if w_t.device != action.device or w_t.dtype != action.dtype:
            w_t, b = w_t.to(action), b.to(action)
        return F.linear(action.clamp(-1.0, 1.0), w_t, b)  # clip(a) @ W + b, any leading dims

    def _inv_apply_transform(self, action: torch.Tensor) -> torch.Tensor:
        if action.ndim == 0 or action.shape[-1] != self.action_dim:
            raise ValueError(
                f"{self.name} action of shape {tuple(action.shape)}; expected last dimension "
                f"d_a = {self.action_dim} (layout: {self.layout()})"
            )
        if action.is_cpu and action.dtype == torch.float32 and not action.requires_grad:
            # the hot path, in numpy: torch's dispatch per op costs more than the maths
            a = action.numpy()
            if not math.isfinite(np.add.reduce(a, None)):  # NaN and ±inf reach the sum
                raise ValueError(f"{self.name} action holds NaN or inf: {action.tolist()}")
            w_t, b = self._numpy_affine
            clipped = np.minimum(np.maximum(a, -1.0), 1.0)  # ufuncs: np.clip wraps them in Python
            return torch.from_numpy(np.add(np.matmul(clipped, w_t), b))
        if not math.isfinite(action.detach().sum()):  # a check, not part of the graph
            raise ValueError(f"{self.name} action holds NaN or inf: {action.tolist()}")
        return self._decode(action)

    @functools.cached_property
    def _numpy_affine(self) -> tuple[np.ndarray, np.ndarray]:
        """(W [d_a, n_cmd], b [n_cmd]) as float32 numpy arrays: command = clip(a) @ W + b."""
        return self._buffers["weight_t"].T.numpy().copy(), self._buffers["bias"].numpy().copy()

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        # Transform._inv_call for our one key pair, without its generic loop (the hot path).
        # `tensordict` is the env's copy of the input: a cast action set here is what the
        # forward transforms (LastAction) read; the caller's tensordict keeps its own.
        action = tensordict.get("action", None)
        if action is None:
            raise KeyError(f"{self.name} controller: 'action' not found in {tensordict}")
        if action.dtype is not torch.float32:
            action = float_action(action)
            tensordict.set("action", action)
        return tensordict.set("command", self._inv_apply_transform(action))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict  # nothing forward: the controller only acts on the input

    def layout(self) -> str:
        nj, nb = self.n_joints, self.n_biarticular
        parts = [f"{nj} θ_eq"]
        if self.kind != "fi":
            parts.append(f"{nj} joint k")
        if self.kind == "mc":
            parts.append(f"{nb} biarticular k")
        return " + ".join(parts)

    def transform_input_spec(self, input_spec):
        # The policy acts through "action"; "command" is what the inverse writes for the
        # base env, so it leaves the action spec (the outer data keeps the normalized
        # action, which LastAction and the replay buffer see).
        command = input_spec["full_action_spec", "command"]
        del input_spec["full_action_spec", "command"]
        batch = command.shape[:-1]
        input_spec["full_action_spec", "action"] = Bounded(
            low=-1.0,
            high=1.0,
            shape=(*batch, self.action_dim),
            dtype=torch.float32,
            device=command.device,
        )
        return input_spec


def make_controller(cfg, *, theta_eq_range, n_biarticular: int, muscles) -> ImpedanceController:
    """The controller of a `controller` config group entry (conf/controller/*.yaml)."""
    return ImpedanceController(
        str(cfg.name),
        theta_eq_range,
        n_biarticular,
        k_max=float(muscles.k_max),
        stiffness=cfg.get("stiffness"),
        fixed_k_max=float(muscles.fixed_k_max),
    )
