"""The ``metawalker`` command line: thin wrappers around the package's rooms.

Every command prints a short human summary, or one JSON object with ``--json``.
Bad arguments give a one-line error on stderr and exit status 2; a failure
while running gives a one-line error and exit status 1. Never a traceback,
unless ``METAWALKER_DEBUG=1`` is set.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from metawalker import __version__
from metawalker.commands.analyze import register_analyze
from metawalker.commands.common import Parser, UsageError
from metawalker.commands.experiments import (
    register_compare,
    register_report,
    register_reproduce,
    register_sweep,
)
from metawalker.commands.learn import register_learn
from metawalker.commands.robot import register_export, register_import, register_onboard
from metawalker.commands.simulate import register_bench, register_model, register_simulate
from metawalker.commands.transfer import register_transfer


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``metawalker`` command: each command's module registers its options."""
    p = Parser(prog="metawalker", description="Learning to control the Meta passive dynamic walker.")
    p.add_argument("--version", action="version", version=f"metawalker {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND")
    register_simulate(sub)
    register_learn(sub)
    register_reproduce(sub)
    register_sweep(sub)
    register_compare(sub)
    register_report(sub)
    register_model(sub)
    register_analyze(sub)
    register_export(sub)
    register_import(sub)
    register_onboard(sub)
    register_transfer(sub)
    register_bench(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``metawalker`` console script."""
    parser = build_parser()
    debug = os.environ.get("METAWALKER_DEBUG") == "1"
    try:
        args = parser.parse_args(argv)
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return status
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (| head): stop quietly, like other tools
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except Exception as exc:
        if debug:
            raise
        from metawalker.io.store import FolderBusyError, NotOurFolderError

        if isinstance(exc, FolderBusyError | NotOurFolderError | PermissionError):  # a refusal, not a bug
            print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
            return 2
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"error: {msg} (set METAWALKER_DEBUG=1 for a traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
