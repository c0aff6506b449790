"""The ``semanticflow`` command line: one module per group of commands, each with
``register(subparsers)`` and its handlers; :mod:`.common` holds what they share.

User errors (:class:`InputError`) print one line and exit 2, without a traceback. The
handlers import torch, scikit-learn, open3d and rerun when they run, never at parser
build, so ``semanticflow --help`` starts quickly.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable

from semanticflow_core import __version__
from semanticflow_core.atomic import check_output_file
from semanticflow_core.errors import InputError

from . import data, demo, evaluate, label, log, model, review, tune, view

# The order of `semanticflow --help`: the data, the method, scoring, the viewers.
GROUPS = (data, label, model, evaluate, review, log, view, tune, demo)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="semanticflow",
        description="SemanticFlow: self-supervised scene flow and instance segmentation "
        "of LiDAR point clouds, and the workbench to debug it.",
    )
    p.add_argument("--version", action="version", version=f"semanticflow {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    for group in GROUPS:
        group.register(sub)
    return p


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning on a line of its own: with a progress bar drawn, the bar is cleared,
    the line written and the bar redrawn below it (a bar leaves its line open)."""
    tqdm = sys.modules.get("tqdm")
    if tqdm is not None and getattr(tqdm.tqdm, "_instances", None):
        with tqdm.tqdm.external_write_mode(file=sys.stderr):
            print(f"semanticflow: warning: {message}", file=sys.stderr)
        return
    print(f"semanticflow: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = _one_line_warning
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        for name in getattr(args, "outputs", ()):  # refuse before hours of work, not after
            check_output_file(getattr(args, name))
        return func(args) or 0
    except InputError as e:
        _close_bars()
        print(f"semanticflow: error: {_as_flag(e, parser, args)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        _close_bars()
        print("semanticflow: interrupted (no partial output was left)", file=sys.stderr)
        return 130


def _as_flag(e: InputError, parser: argparse.ArgumentParser, args) -> InputError:
    """``e`` naming the command's flag where it names a config field the flag sets
    (``LogConfig.arrow_every`` -> ``--arrow-every``, ``context`` -> ``--context``): the
    user typed the flag, not the field."""
    source = e.source or ""
    field = source.split(".", 1)[1] if source.split(".", 1)[0].endswith("Config") else source
    if not field.isidentifier():
        return e
    flag = "--" + field.replace("_", "-")
    sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    command = sub.choices.get(str(getattr(args, "command", ""))) if sub else None
    if command is None or flag not in command._option_string_actions:
        return e
    return InputError(flag, e.problem)


def _close_bars() -> None:
    """Clear every progress bar still drawn, so the message starts its own line (a bar
    left open by a failing stage would otherwise carry the error on its line)."""
    tqdm = sys.modules.get("tqdm")
    if tqdm is None:
        return
    for bar in list(getattr(tqdm.tqdm, "_instances", ())):
        bar.leave = False
        bar.close()


if __name__ == "__main__":
    sys.exit(main())
