"""Issue 4: runners.analyze writes its figures for a trained run (video where a renderer exists)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import train_tiny_run

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    return train_tiny_run(tmp_path_factory.mktemp("analysis") / "run", ["freq=20", "obs=substituted"])


def analyze(run, out, gl=None):
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    if gl:
        env["MUJOCO_GL"] = gl
    return subprocess.run([sys.executable, "-m", "runners.analyze", f"run={run}", "episodes=1", f"out={out}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)


def test_figures_without_a_renderer(trained_run, tmp_path):
    proc = analyze(trained_run, tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("velocity_flat.png", "impedance.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    assert not (tmp_path / "filmstrip.png").exists()
    skipped = [line for line in proc.stderr.splitlines() if "filmstrip and video skipped" in line]
    assert len(skipped) == 1 and "MUJOCO_GL is not set" in skipped[0], proc.stderr[-2000:]
    assert "MUJOCO_GL=egl (system package libegl1)" in skipped[0] and "libosmesa6" in skipped[0]
    assert "Traceback" not in proc.stderr


def test_filmstrip_and_video_with_egl(trained_run, tmp_path):
    probe = subprocess.run([sys.executable, "-c", "from muscoord.rendering import renderer_problem as r; "
                            "import sys; why = r(); print(why); sys.exit(1 if why else 0)"],
                           env={**os.environ, "MUJOCO_GL": "egl"}, capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:
        pytest.skip(f"no EGL renderer here: {probe.stdout.strip()}")
    proc = analyze(trained_run, tmp_path, gl="egl")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "filmstrip.png").stat().st_size > 10_000
    video = [p for p in tmp_path.iterdir() if p.suffix in (".mp4", ".gif")]
    assert video and video[0].stat().st_size > 1_000


def test_bad_arguments(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "runners.analyze", f"run={tmp_path}"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "not a run folder" in proc.stderr
