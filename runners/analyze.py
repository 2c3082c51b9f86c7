"""Analysis figures of trained policies: `python -m runners.analyze run=<run dir>[,<run dir>...]`
[episodes=3] [seed=S] [out=<dir>] [video=true].

Writes to <first run>/analysis/ (or out=):
- velocity_flat.png: ẋ(t) on flat ground, `episodes` episodes per policy, falls marked;
- impedance.png: θ(t) against θ_eq(t) at 600 Hz with k(t) beneath (first run, uneven ground);
- filmstrip.png: rendered gait frames with the control periods shaded;
- episode.mp4 (or .gif): a video of that episode.
Rendering (muscoord.rendering, as LeggedEnv.render) needs MUJOCO_GL=egl (libegl1) or
MUJOCO_GL=osmesa (libosmesa6); without it the plots are still made and the command says,
in one line, why the filmstrip and video were skipped.
"""

from __future__ import annotations

import sys
from pathlib import Path

from muscoord.config import ConfigError
from runners._args import parse_key_values


def main(argv=None) -> list[str]:
    try:
        args = parse_key_values(sys.argv[1:] if argv is None else argv,
                                ("run", "episodes", "seed", "out", "video"), __doc__)
        from muscoord.policies import load_policy  # either learner's run (algo=sac or sb3_sac)

        runs = [Path(r) for r in args["run"].split(",")]
        loaded = [(run, *load_policy(run)) for run in runs]
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    import matplotlib.pyplot as plt

    from muscoord import analysis
    from muscoord.evaluation import eval_seeds
    from muscoord.make import build_env
    from muscoord.rendering import renderer_problem

    out = Path(args.get("out", runs[0] / "analysis"))
    out.mkdir(parents=True, exist_ok=True)
    episodes = int(args.get("episodes", 3))
    written = []

    def episode_seed(cfg) -> int:  # terrain no training or evaluation episode saw
        return int(args.get("seed", eval_seeds(int(cfg.seed), int(cfg.eval.seed_offset)).analyze))

    flat = {}
    for run, cfg, policy, frames in loaded:
        seed = episode_seed(cfg)
        env = build_env(cfg, num_envs=1, seed=seed, terrain="flat", record_substeps=True)
        label = f"{cfg.controller.tag.upper()} {cfg.obs.name} {cfg.freq} Hz s{cfg.seed}"
        flat[label] = [analysis.run_episode(policy, env) for _ in range(episodes)]
    fig = analysis.velocity_figure(flat, float(loaded[0][1].task.target_velocity))
    written.append(str(out / "velocity_flat.png"))
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)

    run, cfg, policy, frames = loaded[0]
    env = build_env(cfg, num_envs=1, seed=episode_seed(cfg), record_substeps=True)
    ep = analysis.run_episode(policy, env)
    base = env.base_env
    pairs = [base.joints[p[0]] if len(p) == 1 else "-".join(base.joints[j] for j in p) for p in base.body.pairs]
    fig = analysis.impedance_figure(ep, base.joints, pairs,
                                    f"{cfg.controller.tag.upper()}, {cfg.obs.name}, {cfg.freq} Hz, "
                                    f"{frames} frames: θ vs θ_eq, and k")
    written.append(str(out / "impedance.png"))
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)

    why = renderer_problem()  # the renderer of LeggedEnv.render, on the recorded poses
    if not why:
        fig = analysis.filmstrip(ep, seconds=min(2.0, ep.t[-1]))
        written.append(str(out / "filmstrip.png"))
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
        if str(args.get("video", "true")).lower() in ("1", "true", "yes"):
            written.append(analysis.write_video(ep, str(out / "episode.mp4")))
    else:
        print(f"filmstrip and video skipped: {why}", file=sys.stderr)
    for path in written:
        print(path)
    return written


if __name__ == "__main__":
    main()
