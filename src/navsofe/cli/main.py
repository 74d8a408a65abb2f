"""The ``navsofe`` command line: a thin layer over the Python API.

Each subcommand lives in its own module ``navsofe.cli.<name>`` that defines
``register(subparsers)``; the module adds its parser and sets ``func`` to a function
taking the parsed arguments and returning the exit status. User errors
(:class:`navsofe.errors.UserError`) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from navsofe.errors import DataWarning, UserError

#: Subcommand modules, in the order ``navsofe --help`` lists them.
COMMAND_MODULES = ["run", "budget", "sweep", "scenarios", "plot", "info", "report", "profile", "spp", "process",
                   "compile"]


def build_parser() -> argparse.ArgumentParser:
    """The ``navsofe`` argument parser, one sub-parser per subcommand module.

    Returns
    -------
    argparse.ArgumentParser
        The parser; each subcommand sets ``func``, its entry function.
    """
    from navsofe import __version__

    parser = argparse.ArgumentParser(
        prog="navsofe",
        description="GPS/INS Kalman filter design and evaluation (covariance and Monte Carlo).",
    )
    parser.add_argument("--version", action="version", version=f"navsofe {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"navsofe.cli.{name}")
        except ModuleNotFoundError as exc:  # a subcommand not installed in this build
            if exc.name == f"navsofe.cli.{name}":
                continue
            raise
        module.register(sub)
    return parser


_python_showwarning = warnings.showwarning


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A :class:`~navsofe.errors.DataWarning` as one line, ``navsofe: warning: <message>``;
    any other warning as Python shows it."""
    if issubclass(category, DataWarning):
        print(f"navsofe: warning: {message}", file=sys.stderr if file is None else file)
    else:
        _python_showwarning(message, category, filename, lineno, file, line)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if argv is None and args.command != "compile":  # the console command: warm numba's cache if cold
        from navsofe.kernels import start_background_warm_up

        start_background_warm_up()
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    warnings.showwarning = _show_warning
    if argv is None:  # the console command: an interrupted run may end itself (cli/run.py)
        from navsofe.cli import run as run_command

        run_command._INTERRUPT["console"] = True
    try:
        code = int(args.func(args) or 0)
    except UserError as exc:
        print(f"navsofe: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("navsofe: interrupted", file=sys.stderr)
        code = 130
    if code == 130 and argv is None:
        # interrupted console command (navsofe run printed its --resume hint): leave now, as
        # tearing the interpreter down takes seconds and everything worth keeping is on disk
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
