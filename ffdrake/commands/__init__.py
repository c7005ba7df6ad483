"""Subcommands of the `ffdrake` command line, one module each (see ffdrake.cli), and the checks of their path
options, one function per kind, each raising an FfdrakeError whose one line names the option and the path. Commands
call them before anything runs (scenario files are checked by ffdrake.scenario.load_scenario)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

from ffdrake.errors import CampaignError, UsageError

if TYPE_CHECKING:
    from ffdrake.traces import Traces


def checked_option(option: str, check, value):
    """check(value) (a validator of the library that raises ValueError), its ValueError as a UsageError naming the
    option."""
    try:
        return check(value)
    except ValueError as exc:
        raise UsageError(f"{option}: {exc}") from None


def add_output_arguments(p) -> None:
    """--json and --quiet, the same for every command that runs something."""
    p.add_argument("--json", action="store_true",
                   help="print the machine-readable summary (one JSON line) instead of the table")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def print_result(args, text: str, machine: dict) -> None:
    """A command's result on stdout: `text` (rounded numbers with units, aligned), or with --json the `machine`
    summary as one JSON line."""
    print(json.dumps(machine) if getattr(args, "json", False) else text)


def _writable_folder(folder: Path, option: str, given: Path) -> None:
    """Create `folder` (and its parents) and check it can be written into; refuse with a line naming `option` and
    the path `given` to it."""
    existing = next(p for p in (folder, *folder.parents) if p.exists())
    if not existing.is_dir():
        raise UsageError(f"{option} {given}: {existing} is a file, so the folder cannot be created; give another "
                         f"{option}.")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{option} {given}: cannot create the folder {folder} ({exc.strerror}); give another "
                         f"{option}.") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {given}: the folder {folder} is not writable; give another {option}.")


def output_dir(path: str | Path, overwrite: bool, *, option: str = "--out") -> Path:
    """The output folder, created: refuse a file, an existing non-empty folder unless `overwrite`, and a folder
    that cannot be created or written into."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {out} is a file; give a folder (new or empty) to write into.")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise UsageError(f"{option} {out}: the folder exists and is not empty; give --overwrite or another {option}.")
    _writable_folder(out, option, out)
    return out


def resume_dir(path: str | Path, *, option: str = "--out") -> Path:
    """The folder of a campaign to resume: it must exist, be a folder and be writable."""
    out = Path(path)
    if not out.exists():
        raise CampaignError(f"--resume: {option} {out} does not exist; run without --resume first.")
    if not out.is_dir():
        raise CampaignError(f"--resume: {option} {out} is a file, not a campaign folder; give the campaign's folder.")
    if not os.access(out, os.W_OK | os.X_OK):
        raise CampaignError(f"--resume: {option} {out}: the folder is not writable; give another {option}.")
    return out


def output_file(path: str | Path, *, option: str = "--out") -> Path:
    """A file to write (replaced if it exists): refuse a folder, and a parent folder that cannot be created or
    written into (the parent is created)."""
    out = Path(path)
    if out.is_dir():
        raise UsageError(f"{option} {out} is a folder; give a file name to write.")
    if out.exists() and not os.access(out, os.W_OK):
        raise UsageError(f"{option} {out}: the file is not writable; give another {option}.")
    _writable_folder(out.parent, option, out)
    return out


def traces_file(path: str | Path, *, option: str = "--traces") -> Traces:
    """The Traces read from an .npz written by ffdrake (refused, naming `option`, if it is missing or not one)."""
    from ffdrake.traces import Traces
    try:
        return Traces.load(path)
    except UsageError as exc:
        raise UsageError(f"{option} {exc}") from None
