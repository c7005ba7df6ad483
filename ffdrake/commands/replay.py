"""`ffdrake replay TRACES.npz ...`: the 3D replay (HTML) of saved traces; `ffdrake replay --serve DIR`:
a Meshcat view of a folder's runs, each replayed as its traces appear (what `--meshcat` of `ffdrake run` and
`ffdrake reproduce` starts in a child process). See ffdrake.visualize and docs/visualization.md."""

from __future__ import annotations

import sys
from pathlib import Path

from ffdrake.errors import UsageError, VisualizeError


def register(sub) -> None:
    from ffdrake.visualize import DEFAULT_PORT, LOOPBACK
    p = sub.add_parser("replay", help="write the 3D replay (HTML) of saved traces, or serve a folder's runs in "
                                      "Meshcat (--serve)",
                       description="Write the 3D replay (NAME_replay.html: opens in a browser, no server, no "
                                   "network) of traces files written by ffdrake run / reproduce, or serve an output "
                                   "folder's runs in Meshcat (--serve).")
    p.add_argument("traces", nargs="*", help="traces files (.npz) written by ffdrake run / reproduce")
    p.add_argument("--out", default=None,
                   help="output file, self-contained (the viewer's 2.2 MB script inline: one file to move or mail; "
                        "one traces file only). Default: NAME_replay.html beside each traces file, loading the "
                        "viewer's script from meshcat_viewer_*.js there (written once per folder)")
    p.add_argument("--serve", metavar="FOLDER", default=None,
                   help="serve a Meshcat view of FOLDER: each NAME.npz's replay as it appears; Enter stops")
    p.add_argument("--port", default=str(DEFAULT_PORT),
                   help=f"--serve: port (default {DEFAULT_PORT}; a port in use: another is taken; none: the first "
                        f"free one from {DEFAULT_PORT})")
    p.add_argument("--host", default=LOOPBACK, help="--serve: address to listen on (default localhost)")
    p.add_argument("--initial", default=None, help="--serve: scenario file whose initial pose to show first")
    p.add_argument("--new-only", action="store_true", help="--serve: ignore the .npz files there already")
    p.add_argument("--messages", action="store_true", help="--serve: JSON lines on stdout (for visualize.LiveView)")
    p.set_defaults(func=run)


def _port(text: str) -> int | None:
    """--port: a number, or none (the first free port)."""
    if text.lower() == "none":
        return None
    try:
        return int(text)
    except ValueError:
        raise UsageError(f"--port {text}: give a port number or none.") from None


def run(args) -> int:
    from ffdrake.commands import output_file
    from ffdrake.traces import Traces
    from ffdrake.visualize import offline_meshcat, save_replay_html, serve_folder
    if args.serve:
        if args.traces or args.out:
            raise UsageError("--serve FOLDER takes no traces files and no --out.")
        try:
            serve_folder(args.serve, port=_port(args.port), host=args.host, initial=args.initial,
                         new_only=args.new_only, messages=sys.stdout if args.messages else None)
        except RuntimeError as exc:  # Meshcat's port or host
            raise VisualizeError(f"--serve: Meshcat could not serve ({exc}); give another --port or --host.") \
                from None
        return 0
    if not args.traces:
        raise UsageError("give traces files (.npz), or --serve FOLDER.")
    if args.out and len(args.traces) > 1:
        raise UsageError("--out takes one traces file; leave it out to write NAME_replay.html beside each.")
    out = output_file(args.out) if args.out else None
    traces = {Path(name): Traces.load(name) for name in args.traces}  # all checked before any is replayed
    meshcat = offline_meshcat()
    for src, tr in traces.items():
        print(save_replay_html(tr, out or src.with_name(f"{src.stem}_replay.html"), meshcat,
                               standalone=out is not None))
    return 0
