"""Atomic writes of JSON and CSV files: a temporary file in the same folder, fsync, os.replace, so that a reader (or
a resumed campaign) sees the old file or the new one, never a torn one."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
from pathlib import Path
from typing import Iterator, Sequence


def jsonable(x):
    """`x` with its non-finite floats as None (strict JSON) and tuples as lists; everything else as is."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    return x


@contextlib.contextmanager
def _replacing(path: Path, newline: str | None = None) -> Iterator:
    """A text file handle on a temporary file next to `path` that replaces `path` when the block ends normally."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", newline=newline) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: Path, data, *, indent: int | None = None) -> None:
    """Write `data` (through `jsonable`) as strict JSON to `path`, atomically."""
    with _replacing(path) as fh:
        json.dump(jsonable(data), fh, allow_nan=False, indent=indent)


def write_csv(path: Path, rows: Sequence[dict], columns: Sequence[str]) -> None:
    """Write `rows` under the header `columns` to `path`, atomically: a missing key or None is an empty cell,
    floats are written with repr (they read back exactly)."""
    with _replacing(path, newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns))
        w.writeheader()
        for r in rows:
            w.writerow({k: "" if r.get(k) is None else repr(r[k]) if isinstance(r[k], float) else r[k]
                        for k in columns})
