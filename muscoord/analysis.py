"""Analysis figures of trained policies (docs/experiment.md §8), from episodes with the 600 Hz trace.

- `velocity_figure`: ẋ(t) on flat ground for one or more policies, falls marked.
- `impedance_figure`: θ(t) against θ_eq(t) per joint at 600 Hz, k(t) beneath.
- `filmstrip`: rendered frames of a gait with the control periods shaded beneath.
- `write_video`: an MP4 (GIF without ffmpeg) of an episode, from the substep poses.

Frames come from `muscoord.rendering.FrameRenderer`, the renderer behind `LeggedEnv.render`
and the Gymnasium env's `render()`, here drawing the recorded 600 Hz poses: set
`MUJOCO_GL=egl` (libegl1, with Mesa's software EGL where there is no GPU) or
`MUJOCO_GL=osmesa` (libosmesa6). `muscoord.rendering.renderer_problem()` says why not
when it cannot render.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from torchrl.envs.utils import ExplorationType, set_exploration_type  # noqa: E402

from muscoord.rendering import HEIGHT, WIDTH, FrameRenderer  # noqa: E402


@dataclass
class Episode:
    """One episode of env 0. Times in s; angles in rad; stiffness in Nm/rad.

    t [T] end time of each control step; forward_velocity [T] (m/s, mean over the period);
    theta_eq [T, n_j] and stiffness [T, n_pairs] commanded for each period; substep_t [T*N],
    joint_angle [T*N, n_j], qpos [T*N, nq] at 600 Hz; fell: whether it ended by a fall.
    """

    control_hz: int
    t: np.ndarray
    forward_velocity: np.ndarray
    theta_eq: np.ndarray
    stiffness: np.ndarray
    substep_t: np.ndarray
    joint_angle: np.ndarray
    qpos: np.ndarray
    fell: bool
    model: mujoco.MjModel


def run_episode(policy, env) -> Episode:
    """Run env 0 of `env` (made with record_substeps=True) for one deterministic episode."""
    base = env.base_env
    controller = env.transform[0]
    td = env.reset()
    model = copy.copy(base.models[0])  # with the terrain of this episode
    rows = {k: [] for k in ("v", "theta_eq", "k", "angle", "qpos")}
    fell = False
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(base.max_steps):
            td = policy(td)
            theta_eq, k = controller.decode(td["action"])
            nxt = env.step(td)["next"]
            rows["v"].append(float(nxt["forward_velocity"][0]))
            rows["theta_eq"].append(theta_eq[0].cpu().numpy())
            rows["k"].append(k[0].cpu().numpy())
            rows["angle"].append(nxt["substeps", "joint_angle"][0].cpu().numpy())
            rows["qpos"].append(nxt["substeps", "qpos"][0].cpu().numpy())
            if nxt["done"][0]:
                fell = bool(nxt["terminated"][0])
                break
            td = nxt
    T, N = len(rows["v"]), base.n_step
    return Episode(
        control_hz=base.control_hz,
        t=np.arange(1, T + 1) / base.control_hz,
        forward_velocity=np.array(rows["v"]),
        theta_eq=np.array(rows["theta_eq"]),
        stiffness=np.array(rows["k"]),
        substep_t=np.arange(T * N) / base.sim_hz,
        joint_angle=np.concatenate(rows["angle"]),
        qpos=np.concatenate(rows["qpos"]),
        fell=fell,
        model=model,
    )


def velocity_figure(episodes: dict[str, list[Episode]], target: float = 1.0):
    """ẋ(t) per policy (a colour each, one line per episode), falls marked with ✕."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (label, eps) in enumerate(episodes.items()):
        c = colors[i % len(colors)]
        for j, ep in enumerate(eps):
            ax.step(ep.t, ep.forward_velocity, where="pre", color=c, alpha=0.8, lw=1.2,
                    label=label if j == 0 else None)
            if ep.fell:
                ax.plot(ep.t[-1], ep.forward_velocity[-1], "x", color=c, ms=10, mew=2.5)
    ax.axhline(target, color="k", ls="--", lw=1, label="target ẋ_d")
    ax.plot([], [], "kx", ms=8, mew=2, label="fall")
    ax.set(xlabel="time (s)", ylabel="forward velocity ẋ (m/s)", title="Forward velocity on flat ground")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def impedance_figure(ep: Episode, joints, pairs, title: str = ""):
    """θ(t) (600 Hz) against θ_eq(t) (held per period) per joint; k(t) per pair beneath."""
    n_j = len(joints)
    fig, axes = plt.subplots(n_j + 1, 1, figsize=(9, 1.9 * (n_j + 1)), sharex=True)
    edges = np.concatenate([[0.0], ep.t])
    for j, name in enumerate(joints):
        ax = axes[j]
        ax.plot(ep.substep_t, np.degrees(ep.joint_angle[:, j]), lw=1, label="θ (600 Hz)")
        ax.stairs(np.degrees(ep.theta_eq[:, j]), edges, lw=1.5, ls="--", label="θ_eq (command)")
        ax.set_ylabel(f"{name} (°)")
        if j == 0:
            ax.legend(loc="upper right", fontsize=8, ncol=2)
    ax = axes[-1]
    for p, name in enumerate(pairs):
        ax.stairs(ep.stiffness[:, p], edges, lw=1.3, label=name)
    ax.set(xlabel="time (s)", ylabel="k (Nm/rad)")
    ax.legend(loc="upper right", fontsize=7, ncol=min(len(pairs), 5))
    fig.suptitle(title or "Joint angles against equilibrium commands, and stiffness")
    fig.tight_layout()
    return fig


def render_frames(ep: Episode, indices, height: int = HEIGHT, width: int = WIDTH) -> list[np.ndarray]:
    """RGB frames uint8 [H, W, 3] of the substep poses at `indices`, from the tracking camera.

    Raises `muscoord.rendering.RendererUnavailable` (one line) without an offscreen GL backend.
    """
    renderer = FrameRenderer(ep.model, height, width)
    try:
        return [renderer.frame(ep.model, ep.qpos[i]) for i in indices]
    finally:
        renderer.close()


def filmstrip(ep: Episode, seconds: float = 1.0, frames: int = 8):
    """`frames` snapshots over the first `seconds`, with the control periods shaded beneath."""
    n_sub = len(ep.substep_t)
    last = min(n_sub - 1, int(seconds * 600))
    idx = np.linspace(0, last, frames).astype(int)
    images = render_frames(ep, idx)
    fig = plt.figure(figsize=(2.0 * frames, 2.6))
    grid = fig.add_gridspec(2, frames, height_ratios=[4, 1], hspace=0.05, wspace=0.02)
    for k, (i, img) in enumerate(zip(idx, images)):
        ax = fig.add_subplot(grid[0, k])
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(f"t = {ep.substep_t[i]:.2f} s", fontsize=8)
    bar = fig.add_subplot(grid[1, :])
    period = 1.0 / ep.control_hz
    t_end = ep.substep_t[last]
    for p in range(int(np.ceil(t_end / period)) + 1):
        if p % 2 == 0:
            bar.axvspan(p * period, (p + 1) * period, color="0.85")
    bar.vlines(ep.substep_t[idx], 0, 1, color="C3", lw=1.5)
    bar.set(xlim=(0, t_end), ylim=(0, 1), yticks=[], xlabel=f"time (s); shaded: control periods of {period:.3f} s")
    return fig


def write_video(ep: Episode, path: str, fps: int = 30) -> str:
    """Write the episode as MP4 (imageio-ffmpeg) or, failing that, GIF; return the path."""
    import imageio.v2 as imageio

    step = max(1, int(round(600 / fps)))
    frames = render_frames(ep, range(0, len(ep.substep_t), step))
    try:
        imageio.mimwrite(path, frames, fps=fps, macro_block_size=8)
        return path
    except Exception:  # no ffmpeg backend: fall back to a GIF
        gif = os.path.splitext(path)[0] + ".gif"
        imageio.mimwrite(gif, frames, duration=1 / fps)
        return gif
