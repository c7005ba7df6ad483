"""The `ffdrake` command line. Each subcommand lives in ffdrake/commands/<name>.py with a `register(subparsers)`
that adds its parser and sets `func`; see `main` for what becomes an error line and what keeps its traceback."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from ffdrake import commands
from ffdrake.errors import FfdrakeError


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ffdrake", description="Free-floating space robots with nonzero momentum.")
    sub = p.add_subparsers(dest="command", required=True)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        importlib.import_module(f"ffdrake.commands.{info.name}").register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand. An FfdrakeError (bad input) becomes one line on stderr and exit 2, an interrupt one line
    and exit 130; any other exception is a bug in ffdrake and propagates with its traceback."""
    args = parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FfdrakeError as exc:
        message = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        print(f"ffdrake {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ffdrake {args.command}: interrupted.", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
