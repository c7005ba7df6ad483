"""Subcommands of the `ffdrake` command line, one module each (see ffdrake.cli)."""

from __future__ import annotations

from pathlib import Path


def output_dir(path: str | Path, overwrite: bool) -> Path:
    """Create the output folder; refuse an existing non-empty one unless `overwrite`."""
    out = Path(path)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"output folder {out} exists and is not empty; give --overwrite or another --out.")
    out.mkdir(parents=True, exist_ok=True)
    return out
