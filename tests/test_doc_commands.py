"""Every documented command is checked (issue 29 items 2 and 5).

Nothing here lists the commands by hand: the README and every page of docs/ are read, and
each `python -m runners.<name> ...` found in a code fence (any language; a fence with `$ `
prompts holds commands after the prompt and their output below) or in an inline code span is
checked as a shell would run it: line continuations joined, leading `VAR=value`, `nice -n 19`,
`/usr/bin/time`, `&&` chains and a trailing `&` or `# comment` taken off, `$HOME` expanded.

- `runners.train` composes (what `--cfg job` prints) and passes what the run checks at its
  start before training (`muscoord.sweep.start_check`), after the checks `runners.train` makes
  before Hydra composes; a multirun (`-m`) is expanded into its jobs and checked as the
  sweeper checks them (with an experiment, as `runners.grid` lists them: one plan per
  experiment and overrides, checked once for every line that launches or lists it). A command
  the page shows refused (its `error:` lines below a `$ ` prompt) must print exactly those
  lines; an inline command may be refused only where its paragraph (or table row) says so.
- `runners.grid` (its jobs: the plan above), `runners.report`, `evaluate`, `analyze`, `bench`
  and any other runner parse their arguments (their first step after the parse is replaced by
  a stop). A `runners.report` in a fence below a launch must report that
  launch's folder (the smoke grid writes outputs/smoke, not outputs/sweeps).
- An argument zsh would glob (`seeds=[0,1,2,3,4]` unquoted: "no matches found") is refused
  in a bash fence and in a runner's inline command, and so is `pip install muscoord...` (in
  a fence or a span): the package is on no index.
- The ```python fences run, page by page in a fresh process with MUJOCO_GL=egl where that
  renders (Sybil evaluates them; a page's fences share one namespace, in a temporary folder).

Skipped, and why: a `runners.train` or `runners.grid` command with a `<placeholder>` (the page
leaves that name open); an inline span that is a usage synopsis (`[--out DIR]`, `<dirs...>`).
A placeholder in a path argument (`run=<run dir>`) is checked with a stand-in path.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pytest
from sybil import Document, Sybil
from sybil.parsers.markdown import PythonCodeBlockParser
from sybil.parsers.markdown.lexers import RawFencedCodeBlockLexer

# the joblib launcher's schema warning, which muscoord.config filters out of every process (pytest resets filters)
pytestmark = pytest.mark.filterwarnings(r"ignore:\s*'hydra/launcher/\w+' is validated against ConfigStore schema")

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCES = RawFencedCodeBlockLexer(info_pattern=re.compile(r"(?P<language>[^\n]*)\n"))
RUNNER = re.compile(r"^python3? -m runners\.\w+")
PLACEHOLDER = re.compile(r"<[^<>\n]*>")
SEPARATORS = {"&&", "||", ";", "|", "&"}
REDIRECTION = re.compile(r"(?<!\S)\d*(?:&>|>>|>|<)&?\s*[^\s;&|]+")  # `> /dev/null`, `2>&1`


@dataclass(frozen=True)
class Command:
    page: str  # README.md, docs/training.md
    line: int
    text: str  # as one line: continuations joined, a `$ ` prompt taken off
    fenced: bool
    language: str = ""
    shown: tuple[str, ...] = ()  # the lines the page shows it printing (below a `$ ` prompt)
    before: tuple[str, ...] = ()  # the commands above it in its fence
    says_refused: bool = False  # an inline span whose paragraph says it is refused

    def expected_errors(self) -> list[str]:
        return [line.strip() for line in self.shown if line.startswith("error:")]

    def expects_refusal(self) -> bool:
        return self.says_refused or bool(self.expected_errors())

    @property
    def id(self) -> str:
        return f"{self.page}:{self.line}"


def fences(page: Path):
    """(first line number, language, lines) of each fenced code block, as Sybil's lexer finds them."""
    document = Document(page.read_text(), str(page))
    for region in FENCES(document):
        first = document.text.count("\n", 0, region.start) + 2
        yield first, region.lexemes["language"].strip(), str(region.lexemes["source"]).splitlines()


def fence_commands(page: Path):
    """Every command line of every non-Python fence of `page`."""
    name = page.relative_to(ROOT).as_posix()
    for first, language, lines in fences(page):
        if language == "python":
            continue
        prompted = any(line.startswith("$ ") for line in lines)
        i, before = 0, []
        while i < len(lines):
            start, text = i, lines[i]
            if prompted and not text.startswith("$ "):
                i += 1
                continue
            text = text.removeprefix("$ ") if prompted else text
            while text.rstrip().endswith("\\") and i + 1 < len(lines):
                i += 1
                text = text.rstrip()[:-1] + " " + lines[i].strip()
            i += 1
            shown = []
            while prompted and i < len(lines) and not lines[i].startswith("$ "):
                shown.append(lines[i])
                i += 1
            if text.strip() and not text.lstrip().startswith("#"):
                yield Command(name, first + start, text.strip(), True, language, tuple(shown), tuple(before))
                before.append(text.strip())


def inline_commands(page: Path):
    """`python -m runners....` in inline code spans outside the fences (a span may wrap a line)."""
    name = page.relative_to(ROOT).as_posix()
    text = page.read_text()
    for first, _, lines in fences(page):  # blank the fences out, keeping the line count
        start = sum(len(line) + 1 for line in text.splitlines()[:first - 1])
        body = "\n".join(lines)
        text = text[:start] + re.sub(r"[^\n]", " ", body) + text[start + len(body):]
    for match in re.finditer(r"`(python3? -m runners\.[^`]*)`", text):
        start, end = text.rfind("\n", 0, match.start()) + 1, text.find("\n", match.end())
        if not text[start:].startswith("|"):  # a table row is its own paragraph
            start, end = text.rfind("\n\n", 0, match.start()) + 1, text.find("\n\n", match.end())
        paragraph = text[start:end if end >= 0 else len(text)]
        yield Command(name, text.count("\n", 0, match.start()) + 1, " ".join(match.group(1).split()), False,
                      says_refused=bool(re.search(r"\brefused\b", paragraph)))


def collect() -> list[Command]:
    return [c for page in PAGES for c in [*fence_commands(page), *inline_commands(page)]]


COMMANDS = collect()


def shell_words(text: str) -> list[list[str]]:
    """The simple commands of a shell line, each as its words (quotes removed, $VARS expanded)."""
    text = REDIRECTION.sub(" ", text)
    lexer = shlex.shlex(text, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    segments, current = [], []
    for token in lexer:
        if token in SEPARATORS:
            segments.append(current)
            current = []
        else:
            current.append(os.path.expandvars(token))
    return [s for s in [*segments, current] if s]


def program(words: list[str]) -> list[str]:
    """The words of a simple command without its env assignments and wrappers (nice, time, env)."""
    words = list(words)
    while words:
        if re.match(r"^[A-Za-z_]\w*=", words[0]):
            words.pop(0)
        elif words[0] == "nice":
            words.pop(0)
            if words and words[0] == "-n":
                words[:2] = []
            elif words and re.match(r"^-\d+$", words[0]):
                words.pop(0)
        elif words[0] in ("time", "/usr/bin/time", "nohup", "setsid", "env"):
            words.pop(0)
            while words and words[0].startswith("-"):
                words.pop(0)
        else:
            return words
    return words


def runner_calls(text: str) -> list[tuple[str, list[str]]]:
    """(runner, its arguments) of each `python -m runners.<runner>` in a shell line."""
    calls = []
    for words in shell_words(text):
        words = program(words)
        if len(words) >= 3 and words[0] in ("python", "python3") and words[1] == "-m" \
                and words[2].startswith("runners."):
            calls.append((words[2].removeprefix("runners."), words[3:]))
    return calls


def unquoted_globs(text: str) -> list[str]:
    """The words of a shell line that zsh would expand as a glob (`[`, `]`, `*`, `?` unquoted)."""
    words, word, quote, escaped, globbing = [], "", None, False, False
    for ch in text + " ":
        if escaped:
            escaped, word = False, word + ch
        elif ch == "\\" and quote != "'":
            escaped, word = True, word + ch
        elif quote:
            quote = None if ch == quote else quote
            word += ch
        elif ch in "'\"":
            quote, word = ch, word + ch
        elif ch == "#" and not word:
            break
        elif ch.isspace():
            if globbing:
                words.append(word)
            word, globbing = "", False
        else:
            globbing |= ch in "[]*?"
            word += ch
    return words


# ---------------------------------------------------------------------------- the runners' checks
class Parsed(Exception):
    """Raised in place of a runner's first step after its arguments were parsed."""


def stop(*args, **kwargs):
    raise Parsed(args, kwargs)


def stderr_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def _compose(overrides):
    from hydra import compose

    return compose("config", overrides=list(overrides), return_hydra_config=True)


def _hydra_ctx():
    from hydra import initialize_config_dir

    from muscoord.config import CONF_DIR

    return initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3")


def _is_hydra(override: str) -> bool:
    return override.lstrip("+~").startswith(("hydra.", "hydra/"))


def _names_folder(override: str) -> bool:
    """hydra.sweep.* and hydra.run.*: the overrides that move a launch's folders."""
    return override.lstrip("+~").startswith(("hydra.sweep.", "hydra.run."))


def train_overrides(args) -> tuple[bool, list[str]]:
    """(multirun, the overrides) of runners.train's arguments (`--cfg job` and `-m` taken off)."""
    multirun, overrides, skip = False, [], False
    for arg in args:
        if skip:
            skip = False
        elif arg in ("-m", "--multirun"):
            multirun = True
        elif arg in ("--cfg", "-c", "--package", "-p"):
            skip = True
        elif not arg.startswith("-"):
            overrides.append(arg)
    return multirun, overrides


@dataclass(frozen=True)
class Plan:
    """An experiment's launch as runners.grid plans it: the jobs of `experiment` with the
    command line's `overrides`, in the folders `folders` (hydra.sweep.dir=...) give them."""

    experiment: str
    overrides: tuple[str, ...]
    folders: tuple[str, ...]


def plan_of(runner: str, args) -> Plan | None:
    """The plan of a `runners.train -m experiment=...` or a `runners.grid` command, else None:
    the launch and its listing share one plan, checked once (a grid's 120 jobs take seconds)."""
    if runner == "train":
        multirun, overrides = train_overrides(args)
        names = [o.split("=", 1)[1] for o in overrides if o.startswith("experiment=")]
        if not multirun or not names:
            return None
        rest = [o for o in overrides if not o.startswith("experiment=")]
    elif runner == "grid":
        words = [a for a in args if not a.startswith("-")]
        if not words:
            return None
        names, rest = [words[0].removeprefix("experiment=")], words[1:]
    else:
        return None
    return Plan(names[-1], tuple(o for o in rest if not _is_hydra(o)), tuple(o for o in rest if _names_folder(o)))


@lru_cache(maxsize=None)
def plan_refusal(plan: Plan) -> str | None:
    """The `error:` line of the first job the launch would refuse, or None."""
    from hydra.errors import HydraException

    from muscoord.config import ConfigError
    from muscoord.grid import grid_jobs, grid_runs
    from muscoord.sweep import hydra_line

    try:
        grid_runs(plan.experiment, grid_jobs(plan.experiment, [*plan.overrides, *plan.folders]), list(plan.folders))
    except ConfigError as error:
        return f"error: {error}"
    except HydraException as error:
        return f"error: {hydra_line(error)}"
    return None


@lru_cache(maxsize=None)
def train_refusals(args: tuple[str, ...]) -> tuple[str, ...]:
    """The `error:` lines runners.train prints for `args` before it would train; () when it
    starts. A launch with a Plan: the checks before Hydra composes and the composition of its
    config with the launcher's overrides only (its jobs: plan_refusal)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException
    from omegaconf import open_dict

    import runners.train as train
    from muscoord.config import ConfigError
    from muscoord.packing import override_keys
    from muscoord.sweep import hydra_line, refusal_summary, refusals, start_check

    multirun, overrides = train_overrides(args)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:  # what runners.train refuses before Hydra composes
            train.refuse_legacy_keys(overrides)
            train.refuse_unknown_options(overrides)
            train.refuse_unknown_keys(overrides)
        except SystemExit as exit_:
            assert exit_.code == 2, err.getvalue()
            return tuple(stderr_lines(err.getvalue()))
    hydra = [o for o in overrides if _is_hydra(o)]
    try:
        if not multirun:
            with _hydra_ctx():
                cfg = _compose(overrides)
            keys = override_keys(cfg.hydra.overrides.task)
            with open_dict(cfg):
                del cfg["hydra"]
            start_check(cfg, keys)
            return ()
        parsed = OverridesParser.create().parse_overrides(overrides)
        if plan_of("train", args) is not None:  # the launcher's overrides compose with the experiment
            with _hydra_ctx():
                _compose([o.input_line for o in parsed if not o.is_sweep_override()])
            return ()
        task = [o for o in parsed if not o.is_hydra_override()]
        jobs = [list(job) for batch in BasicSweeper.split_arguments(task, None) for job in batch]
        with _hydra_ctx():
            lines = refusals(jobs, lambda job: _compose([*job, *hydra]))
        return tuple(f"error: {line}" for line in [*lines, *([refusal_summary(len(lines), len(jobs))] if lines else [])])
    except ConfigError as error:
        return (f"error: {error}",)
    except HydraException as error:
        return (f"error: {hydra_line(error)}",)


@lru_cache(maxsize=None)
def launch_folder(args: tuple[str, ...]) -> Path:
    """Where a runners.train command writes: hydra.sweep.dir for a multirun, else hydra.run.dir."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    multirun, overrides = train_overrides(args)
    fixed = [o.input_line for o in OverridesParser.create().parse_overrides(overrides) if not o.is_sweep_override()]
    with _hydra_ctx():
        cfg = _compose(fixed)
        return Path(str(OmegaConf.select(cfg, "hydra.sweep.dir" if multirun else "hydra.run.dir")))


def related(a: Path, b: Path) -> bool:
    a, b = Path(os.path.normpath(a)), Path(os.path.normpath(b))
    return a == b or a in b.parents or b in a.parents


def run_main(module_name: str, args, monkeypatch, patches=()):
    """Call `runners.<module_name>.main(args)` with each (module, attribute) of `patches`
    replaced by `stop`: ('parsed', what reached the stop), ('ran', stdout) or ('exit', (code, stderr lines))."""
    import importlib

    module = importlib.import_module(f"runners.{module_name}")
    for owner, attribute in patches:
        monkeypatch.setattr(importlib.import_module(owner), attribute, stop)
    err, out = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            module.main(list(args))
    except Parsed as parsed:
        return "parsed", parsed.args
    except SystemExit as exit_:
        if exit_.code in (0, None):
            return "ran", out.getvalue()
        return "exit", (exit_.code, stderr_lines(err.getvalue()))
    return "ran", out.getvalue()


def generic_parse_only(monkeypatch):
    """Any other runner: argparse's parse_args, or runners._args.parse_key_values, then stop."""
    import runners._args

    real_parse, real_kv = argparse.ArgumentParser.parse_args, runners._args.parse_key_values

    def parse_then_stop(self, *args, **kwargs):
        raise Parsed(real_parse(self, *args, **kwargs))

    def key_values_then_stop(*args, **kwargs):
        raise Parsed(real_kv(*args, **kwargs))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
    monkeypatch.setattr(runners._args, "parse_key_values", key_values_then_stop)


# the first step after each runner's parse, replaced by a stop (grid: its planning, run in the plan test)
PARSE_ONLY = {"grid": [("runners.grid", "grid_jobs")],
              "report": [("runners.report", "build_report")],
              "evaluate": [("runners.evaluate", "load_policy")],
              "analyze": [("muscoord.policies", "load_policy")],
              "bench": [("runners.bench", "cpu_ticks")]}


def assert_refused_as_shown(command: Command, got: list[str]) -> None:
    what = f"{command.id}: `{command.text}` prints\n" + "\n".join(got or ["(nothing: it starts)"])
    if command.fenced:
        expected = command.expected_errors()
        assert got == expected, what + "\nthe page shows\n" + "\n".join(expected or ["(nothing: it starts)"])
    else:
        assert not got or command.says_refused, what + "\nand its paragraph does not say it is refused"


def check_call(command: Command, runner: str, args: list[str], tmp_path, monkeypatch) -> None:
    placeholder = any(PLACEHOLDER.search(a) for a in args)
    if runner in ("train", "grid") and placeholder:
        pytest.skip(f"{command.id}: a placeholder stands for a name the page leaves open")
    if runner == "train":
        got = list(train_refusals(tuple(args)))
        if got or plan_of(runner, args) is None:  # a plan's jobs: test_a_documented_launch_plans_its_jobs
            assert_refused_as_shown(command, got)
        return
    args = [PLACEHOLDER.sub(str(tmp_path / "placeholder"), a) for a in args]
    monkeypatch.chdir(tmp_path)  # a runner that reads or writes relative folders finds an empty one
    patches = PARSE_ONLY.get(runner)
    if patches is None:
        generic_parse_only(monkeypatch)
    outcome, detail = run_main(runner, args, monkeypatch, patches or ())
    assert outcome == "parsed", f"{command.id}: `{command.text}` does not parse: {detail}"
    if runner == "report":
        dirs = [Path(d) for d in detail[0][0]]
        launches = [(text, a) for text in command.before for r, a in calls_of_text(text) if r == "train"]
        if launches:  # the report reads what the launch above it wrote
            text, launch = launches[-1]
            folder = launch_folder(tuple(launch))
            assert any(related(d, folder) for d in dirs), (
                f"{command.id}: `{command.text}` reports {[str(d) for d in dirs]}, but the launch above it, "
                f"`{text}`, writes {folder}")


def is_synopsis(command: Command) -> bool:
    return not command.fenced and bool(re.search(r"\[-|\.\.\.", command.text))


def calls_of_text(text: str) -> list[tuple[str, list[str]]]:
    """runner_calls, a `<placeholder>` kept as one word; [] for a line no shell can read."""
    holders = {f"__placeholder{n}__": m.group(0) for n, m in enumerate(PLACEHOLDER.finditer(text))}
    for key, value in holders.items():
        text = text.replace(value, key, 1)
    try:
        calls = runner_calls(text)
    except ValueError:  # an unclosed quote: test_a_documented_shell_line_survives_zsh_and_pip names it
        return []
    for key, value in holders.items():
        calls = [(r, [a.replace(key, value) for a in args]) for r, args in calls]
    return calls


CALLS = [(c, r, a) for c in COMMANDS for r, a in calls_of_text(c.text)]
PLANS: dict[Plan, list[Command]] = {}
for _command, _runner, _args in CALLS:
    if not any(PLACEHOLDER.search(a) for a in _args) and plan_of(_runner, _args) is not None:
        PLANS.setdefault(plan_of(_runner, _args), []).append(_command)


def test_the_pages_hold_commands_of_every_runner():
    assert {"train", "grid", "report", "evaluate", "analyze", "bench"} <= {r for _, r, _ in CALLS}
    assert len(CALLS) > 50 and len(PLANS) >= 5


@pytest.mark.parametrize("command,runner,args", CALLS, ids=[f"{c.id}:{r}" for c, r, _ in CALLS])
def test_a_documented_runner_command_works(command, runner, args, tmp_path, monkeypatch):
    if is_synopsis(command):
        pytest.skip(f"{command.id}: a usage synopsis, `{command.text}`")
    check_call(command, runner, args, tmp_path, monkeypatch)


@pytest.mark.parametrize("plan", list(PLANS), ids=[f"{cs[0].id}:{p.experiment}" for p, cs in PLANS.items()])
def test_a_documented_launch_plans_its_jobs(plan):
    """Every job of a documented `runners.train -m experiment=...` or `runners.grid` passes the
    checks of its start (as the sweeper and the listing check them), or the page says it is refused."""
    got = plan_refusal(plan)
    for command in PLANS[plan]:
        if got is None:
            assert not command.expected_errors(), f"{command.id}: `{command.text}` is not refused, as its page shows"
        elif command.fenced:
            assert command.expected_errors()[:1] == [got], f"{command.id}: `{command.text}` is refused:\n{got}"
        else:
            assert command.says_refused, f"{command.id}: `{command.text}` is refused:\n{got}"


SHELL = [c for c in COMMANDS if c.language in ("bash", "sh", "shell", "console")
         or c.language == "" and (RUNNER.search(c.text) or c.shown) and not is_synopsis(c)]


@pytest.mark.parametrize("command", SHELL, ids=[c.id for c in SHELL])
def test_a_documented_shell_line_survives_zsh_and_pip(command):
    try:
        shell_words(PLACEHOLDER.sub("X", command.text))
    except ValueError as err:  # an unclosed quote
        pytest.fail(f"{command.id}: `{command.text}`: a shell cannot read it ({err})")
    globbed = unquoted_globs(command.text)
    quoted = ", ".join(f'"{w}"' for w in globbed)
    assert not globbed, f"{command.id}: zsh expands {globbed} as a glob ('no matches found'); quote it: {quoted}"
    for words in shell_words(PLACEHOLDER.sub("X", command.text)):
        words = program(words)
        if "pip" in words[:3] and "install" in words:
            named = [w for w in words[words.index("install") + 1:] if re.match(r"^muscoord($|\[)", w)]
            assert not named, (f"{command.id}: `pip install {named[0]}`: muscoord is on no package index; "
                               f"from a clone: pip install -e \".[extra]\"")


def test_inline_pip_installs_name_the_clone():
    """`pip install "muscoord[gym]"` in the text: from a clone it is `pip install -e ".[gym]"`."""
    bad = []
    for page in PAGES:
        text = page.read_text()
        for match in re.finditer(r"`([^`\n]*pip install[^`\n]*)`", text):
            words = shlex.split(match.group(1))
            if any(re.match(r"^muscoord($|\[)", w) for w in words):
                bad.append(f"{page.relative_to(ROOT)}:{text.count(chr(10), 0, match.start()) + 1}: {match.group(1)}")
    assert not bad, "muscoord is on no package index; from a clone: pip install -e \".[extra]\":\n" + "\n".join(bad)


def test_the_top_level_values_of_training_are_keys_of_the_config():
    """docs/training.md's list of top-level values: each one a key `runners.train key=...` takes
    (`terrain` is not: the key is task.terrain.flat)."""
    from omegaconf import open_dict

    from muscoord.checks import unknown_key

    text = (ROOT / "docs" / "training.md").read_text()
    listed = re.search(r"Top-level values:(.*?)(?:\n\n|`python -m)", text, re.S)
    assert listed, "docs/training.md lost its list of top-level values"
    names = [n.removesuffix(".*") for n in re.findall(r"`([\w.*]+)`", listed.group(1))]
    assert {"freq", "seed", "total_frames"} <= set(names), names
    with _hydra_ctx():
        cfg = _compose([])
    with open_dict(cfg):
        del cfg["hydra"]
    wrong = {n: unknown_key(cfg, n) for n in names if unknown_key(cfg, n)}
    assert not wrong, f"docs/training.md lists top-level values that are no keys: {wrong}"


# ---------------------------------------------------------------------------- the Python fences
PYTHON_PAGES = [p for p in PAGES if any(lang == "python" for _, lang, _ in fences(p))]
SYBIL_RUN = """
import sys
from pathlib import Path
from sybil import Sybil
from sybil.parsers.markdown import PythonCodeBlockParser
document = Sybil(parsers=[PythonCodeBlockParser()]).parse(Path(sys.argv[1]))
for example in document:
    print(f"running {sys.argv[1]} line {example.line}", flush=True)
    example.evaluate()
print("ok", flush=True)
"""


@lru_cache(maxsize=1)
def egl_renders() -> bool:
    probe = subprocess.run([sys.executable, "-c", "from muscoord.rendering import renderer_problem as r; "
                            "import sys; sys.exit(1 if r() else 0)"],
                           env={**os.environ, "MUJOCO_GL": "egl"}, capture_output=True, timeout=120)
    return probe.returncode == 0


@pytest.mark.parametrize("page", PYTHON_PAGES, ids=[p.relative_to(ROOT).as_posix() for p in PYTHON_PAGES])
def test_the_python_fences_of_a_page_run(page, tmp_path):
    examples = list(Sybil(parsers=[PythonCodeBlockParser()]).parse(page))
    assert examples, page
    env = {**os.environ, "WANDB_MODE": "disabled", "PYTHONDONTWRITEBYTECODE": "1"}
    if egl_renders():
        env["MUJOCO_GL"] = "egl"
    done = subprocess.run([sys.executable, "-c", SYBIL_RUN, str(page)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    if done.returncode != 0 and "RendererUnavailable" in done.stderr and "MUJOCO_GL" not in env:
        pytest.skip(f"{page.name}: its fences render, and MUJOCO_GL=egl does not render here (libegl1)")
    assert done.returncode == 0, f"{page.name}:\n{done.stdout[-1000:]}\n{done.stderr[-3000:]}"
