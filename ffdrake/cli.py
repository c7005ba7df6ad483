"""The `ffdrake` command line. Each subcommand lives in ffdrake/commands/<name>.py with a `register(subparsers)`
that adds its parser and sets `func`."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from ffdrake import commands


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ffdrake", description="Free-floating space robots with nonzero momentum.")
    sub = p.add_subparsers(dest="command", required=True)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        importlib.import_module(f"ffdrake.commands.{info.name}").register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileExistsError, FileNotFoundError) as exc:  # ffdrake's own errors say what to do
        print(f"ffdrake {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
