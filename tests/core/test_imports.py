"""The layers: the core never imports a viewer or the workbench; ``eval/`` (the metrics)
imports no stage above it; the command line builds without the heavy libraries."""

import ast
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / "semanticflow_core"

BLOCK = """
import sys
for name in ("rerun", "viser", "streamlit", "workbench"):
    sys.modules[name] = None  # any import of these now raises ImportError
import pkgutil, importlib, semanticflow_core
for m in pkgutil.walk_packages(semanticflow_core.__path__, "semanticflow_core."):
    importlib.import_module(m.name)
print("ok")
"""

PARSER = """
import sys
from workbench.cli import build_parser
build_parser()
heavy = ("torch", "sklearn", "open3d", "rerun", "viser", "streamlit", "matplotlib", "scipy")
print(",".join(sorted(m for m in heavy if m in sys.modules)))
"""


def test_core_imports_with_viewers_blocked():
    out = subprocess.run([sys.executable, "-c", BLOCK], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def _imported_packages(path: Path) -> set[str]:
    """The semanticflow_core subpackages a module imports (relative or absolute)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 2 and node.module:  # from ..coarse.x import y
                out.add(node.module.split(".")[0])
            elif node.level == 0 and (node.module or "").startswith("semanticflow_core."):
                out.add(node.module.split(".")[1])
    return out


def test_eval_is_the_metrics_only():
    # eval/ scores what it is given; the stages that make predictions sit above it.
    above = {"coarse", "model", "train", "review", "bench", "baselines", "inspect", "losses"}
    for path in sorted((CORE / "eval").glob("*.py")):
        assert _imported_packages(path) & above == set(), path.name


def test_the_command_line_builds_without_heavy_imports():
    # `semanticflow --help` pays only for what building the parser imports.
    out = subprocess.run([sys.executable, "-c", PARSER], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


LAZY = """
import sys
import semanticflow_core.losses as losses, semanticflow_core.model as model
before = "torch" in sys.modules
cfg = losses.LossConfig  # a torch-free module: still no torch
after_config = "torch" in sys.modules
from semanticflow_core.model.network import SemanticFlowNet
assert model.SemanticFlowNet is SemanticFlowNet
try:
    model.nope
except AttributeError as e:
    print(before, after_config, e)
"""


def test_lazy_packages_import_a_name_on_first_use():
    out = subprocess.run([sys.executable, "-c", LAZY], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == (
        "False False module 'semanticflow_core.model' has no attribute 'nope'"
    )


def _module_graph() -> dict[str, set[str]]:
    """Every module of semanticflow_core and workbench, and the house modules it imports
    anywhere in its body (lazy and TYPE_CHECKING imports count: they are design too)."""
    root = CORE.parent
    mods = {}
    for pkg in ("semanticflow_core", "workbench"):
        for p in (root / pkg).rglob("*.py"):
            parts = list(p.relative_to(root).with_suffix("").parts)
            mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        out = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                out |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom):
                pkg = base[: len(base) - node.level + 1] if node.level else []
                target = ".".join(pkg + ([node.module] if node.module else []))
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    out.add(sub if sub in mods else target)
        graph[name] = {m for m in out if m in mods and m != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = len(index)
                stack.append(w)
                on.add(w)
                work.append((w, iter(sorted(graph[w]))))
            elif w in on:
                low[v] = min(low[v], index[w])
    return out


def test_the_cycle_finder_finds_a_known_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_imports_itself_through_others():
    """A house rule: sim/world and sim/street, cli/review and cli/review_dataset once
    imported each other (through private names)."""
    graph = _module_graph()
    assert "semanticflow_core.sim.terrain" in graph["semanticflow_core.sim.world"]
    assert _cycles(graph) == []
