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
