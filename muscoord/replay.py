"""K replay buffers in one storage (`PackedReplay`), one per member of a pack (docs/experiment.md §7).

Each member writes and samples its own rows with its own generator, so what it samples
does not depend on the pack it trains in.
"""

from __future__ import annotations

import numpy as np
import torch

from muscoord.config import ConfigError
from muscoord.packed_sac import member_generator
from muscoord.packing import check_seeds


class PackedReplay:
    """K replay buffers in one storage: field f is a tensor [K, capacity, *shape].

    Each member writes at its own cursor (a ring: the oldest rows are overwritten once
    full) and samples uniformly over its own filled rows with its own generator
    ("replay" stream of its seed, CPU), so its samples do not depend on the pack.
    """

    def __init__(self, capacity: int, *, seeds, fields: dict, device="cpu", dtypes: dict | None = None):
        self.seeds = check_seeds(seeds)
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ConfigError(f"replay capacity must be an integer >= 1, got {capacity!r}")
        if not fields:
            raise ConfigError("PackedReplay needs at least one field")
        dtypes = dict(dtypes or {})
        unknown = set(dtypes) - set(fields)
        if unknown:
            raise ConfigError(f"dtypes for unknown fields {sorted(unknown)}; fields: {', '.join(fields)}")
        self.K, self.capacity, self.device = len(self.seeds), int(capacity), torch.device(device)
        self.shapes = {name: tuple(int(d) for d in shape) for name, shape in fields.items()}
        self.storage = {name: torch.zeros(self.K, self.capacity, *shape, device=self.device,
                                          dtype=dtypes.get(name, torch.float32))
                        for name, shape in self.shapes.items()}
        self.cursor = [0] * self.K  # the next row each member writes
        self.size = [0] * self.K  # each member's filled rows
        self.generators = [member_generator(s, "replay") for s in self.seeds]

    def extend(self, data: dict) -> None:
        """Append n rows to every member: data[field] of shape [K, n, *shape]."""
        if set(data.keys()) < set(self.shapes):
            missing = sorted(set(self.shapes) - set(data.keys()))
            raise KeyError(f"PackedReplay.extend: no {missing}; fields: {', '.join(self.shapes)}")
        n = None
        for name, shape in self.shapes.items():
            x = data[name]
            if x.dim() < 2 or x.shape[0] != self.K or tuple(x.shape[2:]) != shape or (n is not None and x.shape[1] != n):
                raise ValueError(f"PackedReplay.extend: {name} of shape {tuple(x.shape)}, "
                                 f"expected [K={self.K}, n{', ' if shape else ''}{', '.join(map(str, shape))}]")
            n = x.shape[1]
        if n == 0:
            return
        keep = min(n, self.capacity)  # more rows than fit: the last `capacity` of them
        if len(set(self.cursor)) == 1 and self.cursor[0] + keep <= self.capacity:
            c = self.cursor[0]
            for name, store in self.storage.items():
                store[:, c:c + keep] = data[name][:, n - keep:]
        else:
            start = torch.tensor(self.cursor).unsqueeze(1) + (n - keep)
            rows = (start + torch.arange(keep)) % self.capacity  # [K, keep]
            flat = (rows + torch.arange(self.K).unsqueeze(1) * self.capacity).reshape(-1).to(self.device)
            for name, store in self.storage.items():
                x = data[name][:, n - keep:].reshape(self.K * keep, *self.shapes[name])
                store.view(self.K * self.capacity, *self.shapes[name]).index_copy_(0, flat, x.to(store.dtype))
        self.cursor = [(c + n) % self.capacity for c in self.cursor]
        self.size = [min(s + n, self.capacity) for s in self.size]

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        """batch_size rows per member, uniform with replacement over its filled rows: {field: [K, B, *shape]}."""
        for k, s in enumerate(self.size):
            if s == 0:
                raise ValueError(f"PackedReplay.sample: member {k} (seed {self.seeds[k]}) has no rows yet")
        idx = torch.stack([torch.randint(s, (batch_size,), generator=g) for s, g in zip(self.size, self.generators)])
        flat = (idx + torch.arange(self.K).unsqueeze(1) * self.capacity).reshape(-1).to(self.device)
        return {name: store.view(self.K * self.capacity, *self.shapes[name]).index_select(0, flat)
                .view(self.K, batch_size, *self.shapes[name]) for name, store in self.storage.items()}

    def member_state(self, k: int) -> dict:
        """Member k's filled rows (CPU copies), cursor, size and generator state."""
        s = self.size[k]
        return {"seed": self.seeds[k], "capacity": self.capacity, "cursor": self.cursor[k], "size": s,
                "fields": {name: store[k, :s].clone().cpu() for name, store in self.storage.items()},
                "generator": self.generators[k].get_state()}

    def load_member_state(self, k: int, state: dict) -> None:
        """Restore a `member_state` into slot k exactly (same samples afterwards). A state of
        another capacity (a run extended to a larger total_frames) keeps its rows oldest first
        (the newest `capacity` of them when it held more), as a buffer of this capacity that had
        taken the same rows would hold them."""
        if state["seed"] != self.seeds[k]:
            raise ValueError(f"PackedReplay.load_member_state: state of seed {state['seed']} into member {k}, "
                             f"which is seed {self.seeds[k]}")
        s, cursor, fields = int(state["size"]), int(state["cursor"]), state["fields"]
        if state["capacity"] != self.capacity:
            if s == int(state["capacity"]):  # full: its ring starts at the cursor
                fields = {name: torch.cat([f[cursor:], f[:cursor]]) for name, f in fields.items()}
            keep = min(s, self.capacity)
            fields = {name: f[s - keep:] for name, f in fields.items()}
            s, cursor = keep, keep % self.capacity
        for name, store in self.storage.items():
            store[k, :s] = fields[name].to(self.device)
        self.cursor[k], self.size[k] = cursor, s
        self.generators[k].set_state(state["generator"])

    def __len__(self) -> int:
        """The fewest filled rows of any member."""
        return min(self.size)
