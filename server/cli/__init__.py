"""The ``covcon`` command line: one module per subcommand, each with its ``add_parser``.

Bad input gets one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from . import _agent, _db, _demo, _export, _run, _serve, _sweep

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse's default prints usage; keep one line
        self.exit(2, f"covcon: error: {message}\n")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="covcon", description="CovCon cooperative coverage mission console")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module in (_demo, _serve, _agent, _run, _sweep, _export, _db):  # covcon --help's order
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError, KeyError, OSError) as exc:
        print(f"covcon: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # zenoh.ZError (no console at --connect, bad config) and kin
        if type(exc).__module__.split(".")[0] != "zenoh":
            raise
        msg = str(exc).split("  at ")[0].strip()  # drop the Rust source location
        print(f"covcon: error: zenoh: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("covcon: interrupted", file=sys.stderr)
        return 130
