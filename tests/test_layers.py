"""The import rule (docs/architecture.md): muscoord's modules import one way, down the layers.

Every module's imports of muscoord modules are read with `ast` (module level and inside
functions alike): none may reach a higher layer, none may sit inside a function (a
function-local import is how a cycle hides), and the import graph has no cycle.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "muscoord"

# Top to bottom; a module may import its own layer and the layers below. A module is placed
# by its longest listed prefix (muscoord.report covers muscoord.report.*).
LAYERS = [
    ("tools", ["muscoord.grid", "muscoord.sweep", "muscoord.report", "muscoord.publish", "muscoord.analysis", "muscoord.bench"]),
    ("entry", ["muscoord.train", "muscoord.policies"]),
    ("learners", ["muscoord.learners", "muscoord.packed_sac", "muscoord.replay"]),
    ("the run's life", ["muscoord.rundir", "muscoord.bookkeeping", "muscoord.packing", "muscoord.checks"]),
    ("building blocks", ["muscoord.make", "muscoord.gym", "muscoord.evaluation", "muscoord.episode_terms", "muscoord.hardware", "muscoord.checkpoint",
                         "muscoord.runlock", "muscoord.stopping", "muscoord.priority", "muscoord.threads", "muscoord.metrics", "muscoord.loggers",
                         "muscoord.provenance", "muscoord (the package's __init__)"]),
    ("physics and views", ["muscoord.env", "muscoord.controllers", "muscoord.observations", "muscoord.muscles",
                           "muscoord.mirror", "muscoord.bodies", "muscoord.task", "muscoord.rendering"]),
    ("config", ["muscoord.config", "muscoord.conf"]),
]
# The one function-local import allowed: the package's PEP 562 `__getattr__` loads
# muscoord.make (torch, TorchRL, MuJoCo) on the first `muscoord.make_env`, so that
# `import muscoord` (every runner's first import) stays light. Same layer, no cycle.
LAZY_ATTRIBUTES = {("muscoord", "muscoord.make")}
RANK = {prefix: rank for rank, (_, prefixes) in enumerate(LAYERS) for prefix in prefixes}


def layer_of(module: str) -> int:
    """The rank (0 = top) of `module`; KeyError for a module no layer lists."""
    if module == "muscoord":
        return RANK["muscoord (the package's __init__)"]
    parts = module.split(".")
    for n in range(len(parts), 1, -1):
        prefix = ".".join(parts[:n])
        if prefix in RANK:
            return RANK[prefix]
    raise KeyError(module)


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path, root: Path) -> list[tuple[str, int, bool]]:
    """(imported muscoord module, line, inside a function) for every import in the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = []

    def visit(node, in_function: bool):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                out.extend((a.name, child.lineno, in_function) for a in child.names if a.name.split(".")[0] == "muscoord")
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:  # relative: from . import x
                    anchor = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                if base.split(".")[0] != "muscoord":
                    continue
                for alias in child.names:  # `from muscoord import training` names a module
                    candidate = f"{base}.{alias.name}"
                    is_module = (root.parent / Path(*candidate.split("."))).with_suffix(".py").exists() or \
                        (root.parent / Path(*candidate.split(".")) / "__init__.py").exists()
                    out.append((candidate if is_module else base, child.lineno, in_function))
            visit(child, inner)

    visit(tree, False)
    return out


def graph(root: Path = PACKAGE) -> dict[str, list[tuple[str, int, bool]]]:
    return {module_name(p, root): imports(p, root) for p in sorted(root.rglob("*.py"))}


def violations(root: Path = PACKAGE) -> list[str]:
    """Every broken rule, one line each: an unplaced module, an upward import, a
    function-local import, a cycle."""
    edges = graph(root)
    out = []
    for module, targets in edges.items():
        try:
            own = layer_of(module)
        except KeyError:
            out.append(f"{module}: in no layer of tests/test_layers.py LAYERS; place it")
            continue
        for target, line, in_function in targets:
            if target == module:
                continue
            if in_function and (module, target) not in LAZY_ATTRIBUTES:
                out.append(f"{module}:{line} imports {target} inside a function")
            try:
                theirs = layer_of(target)
            except KeyError:
                out.append(f"{module}:{line} imports {target}, which no layer lists")
                continue
            if theirs < own:
                out.append(f"{module}:{line} imports {target} from a higher layer "
                           f"({LAYERS[theirs][0]} above {LAYERS[own][0]})")
    out += [f"import cycle: {' -> '.join(cycle)}" for cycle in cycles(edges)]
    return list(dict.fromkeys(out))


def cycles(edges) -> list[list[str]]:
    """One cycle per strongly connected group of modules that import each other."""
    graph_ = {m: sorted({t for t, _, _ in ts if t in edges and t != m}) for m, ts in edges.items()}
    found, state = [], {}

    def walk(node, path):
        state[node] = "open"
        for nxt in graph_[node]:
            if state.get(nxt) == "open":
                found.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                walk(nxt, path + [nxt])
        state[node] = "done"

    for node in graph_:
        if node not in state:
            walk(node, [node])
    return found


def test_muscoord_imports_run_one_way_down_the_layers():
    problems = violations()
    assert not problems, "\n".join(problems)


def test_the_rule_catches_an_upward_import_a_local_import_and_a_cycle(tmp_path):
    """The checker itself, on a made-up package: each kind of break is reported."""
    root = tmp_path / "muscoord"
    (root / "learners").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "learners" / "__init__.py").write_text("")
    (root / "config.py").write_text("from muscoord import train\n")  # config reaches the top
    (root / "train.py").write_text("from muscoord.learners import packed\n")
    (root / "learners" / "packed.py").write_text("def f():\n    from muscoord import train\n")  # local, and a cycle
    problems = "\n".join(violations(root))
    assert "muscoord.config:1 imports muscoord.train from a higher layer" in problems
    assert "muscoord.learners.packed:2 imports muscoord.train inside a function" in problems
    assert "import cycle: " in problems and "muscoord.train" in problems
    assert len(violations(root)) >= 4


@pytest.mark.parametrize("code", ["import muscoord.packing", "import muscoord.grid", "import muscoord.sweep",
                                  "import runners.grid; runners.grid.main(['experiment=smoke_grid', '--summary'])"])
def test_the_grid_planner_loads_no_torch(code):
    """muscoord.packing, the grid planner and a sweep's check plan seeds, folders and configs
    without torch, TorchRL or MuJoCo (a grid listing, a refused sweep: about a second). Run
    in a fresh process: checks.resolve_device's import of torch, inside the function, is
    one the planner never calls."""
    probe = f"{code}\nimport sys\nprint(sorted({{'torch', 'torchrl', 'tensordict', 'mujoco'}} & set(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", probe], cwd=PACKAGE.parent, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "[]", done.stdout
