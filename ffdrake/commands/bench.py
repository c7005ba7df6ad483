"""`ffdrake bench --out FILE.json [--quick] [--breakdown] [--peer pinocchio]`: the benchmark (prints tables, writes JSON); see
ffdrake.benchmark and docs/performance.md."""

from __future__ import annotations

import sys

from ffdrake.atomic import jsonable
from ffdrake.commands import add_output_arguments, print_result


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmark: cost per evaluation, wall time per simulated second, scaling",
                       description="Time one evaluation of each block and of the dynamics, one control tick through "
                                   "the Drake systems, the wall time per simulated second of the paper's scenario "
                                   "(each controller, continuous and sampled at 2 kHz), a 20-member robustness "
                                   "campaign on all cores, the growth with the number of joints and where each "
                                   "microsecond of a control tick goes in each scenario family; print tables "
                                   "and write the figures (medians and spread) as JSON. A benchmark, not a test: "
                                   "run it on an idle machine (the load average is recorded).")
    p.add_argument("--out", required=True, help="JSON file to write (replaced if it exists)")
    p.add_argument("--quick", action="store_true", help="a reduced version that runs in seconds (counts and "
                                                        "durations cut; the figures are rough)")
    p.add_argument("--breakdown", action="store_true", help="only the per-tick breakdown: the plant, each system, "
                                                            "the holds, the loggers, the monitor and the rest, in "
                                                            "us per control tick of each scenario family")
    p.add_argument("--peer", choices=("pinocchio",), help="also time the decoupling law written with Pinocchio's "
                                                          "terms and numpy (ffdrake.pinocchio_peer; the extra "
                                                          "ffdrake[pinocchio]) beside the compiled law, in the same run")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ffdrake.benchmark import run as bench, table, write
    from ffdrake.commands import output_file
    out = output_file(args.out)
    result = bench(quick=args.quick, only=["breakdown"] if args.breakdown else None, peer=args.peer,
                   log=None if args.quiet else lambda msg: print(f"bench: {msg}", file=sys.stderr, flush=True))
    write(out, result)
    print_result(args, f"{table(result)}\n\nwritten to {out}", jsonable({"out": str(out), **result}))
    return 0
