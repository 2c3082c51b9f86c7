"""A built wheel carries conf/ and works outside the checkout (issue 13 item 8).

Builds a wheel of the checkout into a temp dir (no network, no build isolation), installs
it with --no-deps into a fresh venv that sees this environment's site-packages (torch,
torchrl, mujoco ...; this environment a venv, as the README installs, or the system Python),
then from a temp working directory runs `make_env` for one step and `python -m runners.train
--cfg job` in that venv, checking the venv's muscoord is the one imported and not the
checkout's (the editable install's finder is visible there too). And CI installs as the
README says (issue 29 item 6).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CONF_YAMLS = sorted(p.relative_to(REPO / "conf").as_posix() for p in (REPO / "conf").rglob("*.yaml"))


def _clean_env() -> dict[str, str]:
    """This environment without anything that points Python at the checkout."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["WANDB_MODE"] = "disabled"
    return env


def _run(cmd, cwd, timeout=120) -> subprocess.CompletedProcess:
    done = subprocess.run(cmd, cwd=cwd, env=_clean_env(), capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{' '.join(map(str, cmd))} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done


def site_dirs(python) -> list[str]:
    """The site-packages folders of the interpreter `python` (purelib and platlib)."""
    code = "import sysconfig; print(sysconfig.get_path('purelib')); print(sysconfig.get_path('platlib'))"
    out = subprocess.run([str(python), "-c", code], capture_output=True, text=True, check=True, env=_clean_env()).stdout
    return list(dict.fromkeys(out.split()))


def see_this_environment(python) -> None:
    """Let the new venv of `python` see this environment's packages (torch, torchrl, mujoco ...).

    system_site_packages=True shows it the *base* interpreter's site-packages only: run from a
    venv (as most users install), this venv's own packages stay invisible there (issue 29:
    `ModuleNotFoundError: No module named 'omegaconf'`). A .pth file in the new venv names this
    environment's site-packages, after the new venv's own, so the installed wheel comes first.
    Its .pth files are not run (a plain path line), so the editable install's finder of this
    environment, which would serve the checkout's muscoord, stays out."""
    ours = [d for d in dict.fromkeys([sysconfig.get_path("purelib"), sysconfig.get_path("platlib")]) if d]
    inner = site_dirs(python)
    (Path(inner[0]) / "outer-environment.pth").write_text("".join(f"{d}\n" for d in ours if d not in inner))


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory):
    """(wheel path, venv python) with the checkout's wheel installed, no deps."""
    tmp = tmp_path_factory.mktemp("packaging")
    # Build from a copy of what the wheel is made of, so no build/ or *.egg-info lands in
    # the checkout (setuptools writes both beside pyproject.toml).
    src = tmp / "src"
    src.mkdir()
    shutil.copy2(REPO / "pyproject.toml", src)
    for folder in ("muscoord", "runners", "conf", "hydra_plugins"):
        shutil.copytree(REPO / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__"))
    wheels = tmp / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation",
          "--no-index", "-q", "-w", str(wheels)], cwd=tmp, timeout=180)
    (wheel,) = wheels.glob("muscoord-*.whl")
    env_dir = tmp / "venv"
    venv.create(env_dir, system_site_packages=True, with_pip=False)
    python = env_dir / "bin" / "python"
    see_this_environment(python)
    # The outer pip installs into the venv's prefix: --ignore-installed so the editable
    # muscoord of this environment is neither taken as satisfying it nor uninstalled.
    _run([python, "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", "-q", str(wheel)],
         cwd=tmp, timeout=180)
    return wheel, python, env_dir


def test_wheel_holds_every_conf_yaml(wheel_venv):
    wheel, _, _ = wheel_venv
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [y for y in CONF_YAMLS if f"muscoord/conf/{y}" not in names]
    assert not missing, f"wheel {wheel.name} lacks conf files: {missing}"
    assert "conf/config.yaml" not in names, "conf/ must ship inside the muscoord package, not as a top-level folder"
    assert {"hydra/launcher/joblib.yaml", "experiment/smoke_grid.yaml", "config.yaml"} <= set(CONF_YAMLS)
    # pyproject.toml lists the packages by hand: a new subpackage must be added there.
    sources = sorted(p.relative_to(REPO).as_posix() for folder in ("muscoord", "runners", "hydra_plugins")
                     for p in (REPO / folder).rglob("*") if p.suffix in (".py", ".xml"))
    unlisted = [s for s in sources if s not in names]
    assert not unlisted, f"wheel lacks {unlisted}: add their package to [tool.setuptools] packages in pyproject.toml"


def test_installed_wheel_runs_outside_checkout(wheel_venv, tmp_path):
    _, python, env_dir = wheel_venv
    work = tmp_path / "elsewhere"
    work.mkdir()
    probe = (
        "import muscoord, runners, muscoord.config as c\n"
        "from muscoord import make_env\n"
        "env = make_env('monoped', 'mc', 'nominal', freq=20)\n"
        "td = env.rand_step(env.reset())\n"
        "assert td['next', 'observation'].isfinite().all()\n"
        "print(muscoord.__file__); print(runners.__file__); print(c.CONF_DIR)\n"
    )
    seen = _run([python, "-c", "import sys; print('\\n'.join(sys.path))"], cwd=work).stdout.split("\n")
    ours = sysconfig.get_path("purelib")
    assert ours in seen, f"the venv does not see this environment's packages ({ours}): {seen}"
    lines = _run([python, "-c", probe], cwd=work).stdout.strip().splitlines()[-3:]
    venv_root = env_dir.resolve()
    for shown in lines:
        path = Path(shown).resolve()
        assert path.is_relative_to(venv_root), f"{shown} is not inside the venv {venv_root} (the checkout leaked in)"
        assert not path.is_relative_to(REPO), f"{shown} comes from the checkout"
    assert Path(lines[2]).name == "conf" and (Path(lines[2]) / "task" / "monoped.yaml").is_file()

    job = _run([python, "-m", "runners.train", "--cfg", "job"], cwd=work).stdout
    assert "task:" in job and "controller:" in job and "algo:" in job, job
    assert not (work / "outputs").exists(), "--cfg job must compose only, writing no run folder"

    # the wheel's sweeper (hydra_plugins/muscoord_sweeper) checks a multirun's jobs
    refused = subprocess.run([python, "-m", "runners.train", "-m", "freq=20,7"], cwd=work, env=_clean_env(),
                             capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "error: job #1 (freq=7): freq 7 Hz" in refused.stderr, refused.stderr[-2000:]
    assert not (work / "outputs").exists()


def readme_top_lines() -> list[str]:
    """The two commands the README opens with, their comments taken off."""
    text = (REPO / "README.md").read_text()
    fence = text[text.index("```bash\n") + len("```bash\n"):]
    return [line.split("   #")[0].strip() for line in fence[:fence.index("```")].splitlines()]


def test_ci_installs_as_the_readme_says():
    """The README's first line makes a venv, installs into it and trains; its second runs the
    tests. .ci/run runs the same install (the first line without the training) and the same
    test command, so CI runs what a user runs."""
    install, tests = readme_top_lines()
    steps = [s.strip() for s in install.split("&&")]
    assert steps[0].startswith("python -m venv ") and steps[1].startswith(". ") and steps[-1] == "python -m runners.train"
    assert 'python -m pip install -e ".[dev]"' in steps
    assert tests == "python -m pytest -q -n auto"
    ci = [line.strip() for line in (REPO / ".ci" / "run").read_text().splitlines()]
    assert " && ".join(steps[:-1]) in ci, f".ci/run does not install as the README says: {' && '.join(steps[:-1])}"
    assert tests in ci
    assert ci.index(" && ".join(steps[:-1])) < ci.index(tests)
