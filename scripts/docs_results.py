"""Write the measured results that the documentation shows, under docs/measurements/NAME/ (small JSON and PNG only),
each with meta.json: the command, the date, the machine, the load, the versions and the commit they came from.

    python scripts/docs_results.py reproduce          # ffdrake reproduce (~6 min): summary.json, Figs. 2-5, thrusters, tumbling
    python scripts/docs_results.py campaign           # ffdrake montecarlo, the paper's 20 members (~1 min)
    python scripts/docs_results.py singularity        # ffdrake singularity on paper_sec7 (~1-2 min)
    python scripts/docs_results.py tumbling           # ffdrake singularity on tumbling_target: the window (~20 min)
    python scripts/docs_results.py bench              # ffdrake bench, full (~4 min; run it on an idle machine)
    python scripts/docs_results.py compare            # ffdrake compare, full (~25 min on 2 busy cores)
    python scripts/docs_results.py thrusters          # ffdrake singularity --dumping 2,5,10,20 (~5 min)
    python scripts/docs_results.py thrusters_campaign # ffdrake montecarlo on paper_sec7_thrusters, 4 members, 30 s
    python scripts/docs_results.py observer           # ffdrake observer: the camera30hz report (~3 min)
    python scripts/docs_results.py composed           # ffdrake run tumbling_target_camera30hz (~3 min)
    python scripts/docs_results.py capture            # ffdrake run capture_tumbling (~3 min)
    python scripts/docs_results.py capture_campaign   # ffdrake montecarlo --capture, 20 members, 30 s (~1.5 h on 2 cores)
    python scripts/docs_results.py observer_sweep     # ffdrake observer --sweep, 20 models, 8 s (~1.5 h on 2 cores)
    python scripts/docs_results.py ci                 # .ci/run on a fresh clone of HEAD, then its fast layer (~10 min)
    python scripts/docs_results.py all

Extra arguments after `--` go to the ffdrake command (e.g. `compare -- --n 5`). A long job may be run apart
(into any folder, with the job's command as meta.json will state it) and imported with `--from DIR --commit SHA`:
the files are copied as the job would, with the wall time of the folder's own compare.json or campaign.json. The pages read these files when
the documentation builds: no measured figure is typed into a page. tests/test_docs.py checks that the committed
reproduce summary is what the code produces.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

from ffdrake.atomic import write_json
from headline_screenshot import screenshot_headline

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "measurements"

# name -> (ffdrake arguments before --out, files to keep from the output folder, whether --out is a file)
JOBS = {
    "reproduce": (["reproduce", "--no-html"], ["summary.json", "fig2_error_norm.png", "fig3_joint_angles.png",
                                  "fig4_base_attitude.png", "fig5_nullspace_velocity.png", "thrusters_momentum.png",
                                  "thrusters_thrusts.png", "thrusters_error_norm.png", "thrusters_sigma_min.png",
                                  "tumbling_errors.png", "tumbling_sigma_min.png", "headline.png"], False),
    "campaign": (["montecarlo", "--workers", "2", "--quiet"], ["summary.json", "envelope.png"], False),
    "bench": (["bench", "--peer", "pinocchio"], ["bench.json"], True),
    "singularity": (["singularity", "--scenario", "paper_sec7"], ["summary.json", "sigma_min_slice.png",
                                                                 "sigma_min_time.png", "leave_Q_sweep.png"], False),
    "tumbling": (["singularity", "--scenario", "tumbling_target", "--simulate-rates", "--best-momentum"],
                 ["summary.json", "window_against_rate.png", "sigma_min_time.png", "tumbling_errors.png"], False),
    "compare": (["compare", "--workers", "2"], ["compare.json", "compare.csv", "compare_metrics.png",
                                                "compare_responses.png", "compare_uncertainty.png"], False),
    # the latest dump start per thrust level (the maps of the singularity job kept small: not kept here)
    "thrusters": (["singularity", "--scenario", "paper_sec7", "--dumping", "2,5,10,20", "--grid", "5", "--scales",
                   "1"], ["dumping.json", "dumping.png"], False),
    # 30 s: the dump (from 6 s, done by ~11 s) and past 18.1 s, where the run without thrusters leaves Q
    "thrusters_campaign": (["montecarlo", "--scenario", "paper_sec7_thrusters", "--n", "4", "--duration", "30",
                            "--workers", "2", "--quiet"], ["summary.json", "envelope.png"], False),
    "observer": (["observer"], ["summary.json", "h_estimate.png", "ee_error.png", "innovations.png"], False),
    # every feature at once: a tumbling target, the 30 Hz camera 50 ms late through the observer, the thrusters
    "composed": (["run", "tumbling_target_camera30hz", "--no-html"],
                 ["summary.json", "tumbling_errors.png", "tumbling_sigma_min.png", "thrusters_momentum.png",
                  "thrusters_thrusts.png"], False),
    # the whole capture: approach, synchronize, grasp, detumble
    "capture": (["run", "capture_tumbling", "--no-html"],
                ["summary.json", "capture_ee_error.png", "capture_relative_twist.png", "capture_grasp_load.png",
                 "capture_momentum.png", "capture_thrust_sigma.png", "capture_filter.png"], False),
    # the full capture campaign: 20 members of 30 s per case (~1.5 h on 2 cores), run apart (resumable with
    # --resume) and imported with --from; CI runs a version of 2 members (tests/test_capture_campaign.py)
    "capture_campaign": (["montecarlo", "--capture", "--workers", "2", "--quiet"],
                         ["capture_summary.json", "capture_cases.csv", "capture_envelope.png"], False),
    # the reduced sweep (1 uncertain model, 8 s, noise x1); the full one: ffdrake observer --sweep --out DIR
    "observer_sweep": (["observer", "--sweep", "--workers", "2", "--quiet", "--n", "20", "--duration", "8"],
                       ["observer_sweep.json", "observer_sweep.csv", "final_error_vs_latency.png"], False),
}
# The test suite's own timing (`ci`, not an ffdrake command): `.ci/run` as CI runs it, then the README's fast layer.
CI_COMMAND = "CI=true bash .ci/run (a fresh clone of HEAD); then .venv/bin/python -m pytest -m 'not slow' in it"
FAST_LAYER = ["-m", "pytest", "-m", "not slow", "-q", "-p", "no:cacheprovider"]
CI_FILES = ["ci.json"]
_SUMMARY = re.compile(r"^(?:=+ )?(?P<passed>\d+) passed(?:, (?P<skipped>\d+) skipped)?.* in (?P<s>[\d.]+)s")
_DURATION = re.compile(r"^(?P<s>[\d.]+)s (?P<phase>call|setup|teardown)\s+(?P<test>\S+)")
# job -> the screenshot of its report page's claims block kept with its files (scripts/headline_screenshot.py)
SCREENSHOTS = {"reproduce": "headline.png"}
VERSIONS = ("ffdrake", "drake", "numpy", "scipy", "numba", "matplotlib")


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in VERSIONS:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _commit() -> str:
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "ffdrake"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return sha + ("+changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _cpu_model() -> str:
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    return next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")),
                platform.processor())


def machine(load_before: float) -> dict:
    return {"platform": platform.platform(terse=True), "machine": platform.machine(),
            "processor": _cpu_model(), "cpus": os.cpu_count(), "load_before": round(load_before, 2),
            "load_after": round(os.getloadavg()[0], 2)}


def run(name: str, extra: list[str]) -> Path:
    """Run one job into a scratch folder and copy its small outputs with meta.json into docs/measurements/NAME/."""
    args, keep, out_is_file = JOBS[name]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / (keep[0] if out_is_file else "out")
        cmd = [sys.executable, "-m", "ffdrake.cli", *args, "--out", str(out), *extra]
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
               "MPLBACKEND": "Agg"}
        load, t0 = os.getloadavg()[0], time.perf_counter()
        print(f"docs_results: {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
        subprocess.run(cmd, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        if name in SCREENSHOTS:  # the page's claims block as a reader sees it (the README shows it)
            screenshot_headline(out / "index.html", out / SCREENSHOTS[name])
        return _keep(name, out.parent if out_is_file else out, extra, wall=wall, machine_info=machine(load),
                     commit=_commit())


def pytest_summary(output: str) -> dict:
    """pytest's closing line and its --durations lines from a run's output: passed, skipped, pytest_s and slowest
    ([{test, phase, s}], as pytest listed them). Raises ValueError if the output has no closing line."""
    found = [m for m in map(_SUMMARY.match, output.splitlines()) if m]
    if not found:
        raise ValueError("docs_results ci: the run printed no pytest summary line (see its output above).")
    last = found[-1]
    slowest = [{"test": m["test"], "phase": m["phase"], "s": float(m["s"])}
               for m in map(_DURATION.match, output.splitlines()) if m]
    return {"passed": int(last["passed"]), "skipped": int(last["skipped"] or 0), "pytest_s": float(last["s"]),
            "slowest": slowest}


def ci_timing() -> Path:
    """docs/measurements/ci/: `.ci/run` on a fresh clone of HEAD (setup from scratch, every test, the docs) timed as
    a whole, its pytest summary and slowest tests, then the fast layer in that clone (numba's cache warm, as a
    developer runs it)."""
    load, commit = os.getloadavg()[0], _commit()
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
        env.update(CI="true", PYTEST_ADDOPTS="--durations=25")
        print(f"docs_results: bash .ci/run in {clone}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        ci = subprocess.run(["bash", ".ci/run"], cwd=clone, env=env, stdin=subprocess.DEVNULL, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        ci_s = time.perf_counter() - t0
        if ci.returncode != 0:
            print(ci.stdout[-5000:], file=sys.stderr)
            raise SystemExit(f"docs_results ci: .ci/run failed (exit {ci.returncode}) after {ci_s:.0f} s.")
        env.pop("PYTEST_ADDOPTS")
        t0 = time.perf_counter()
        fast = subprocess.run([str(clone / ".venv" / "bin" / "python"), *FAST_LAYER], cwd=clone, env=env,
                              stdin=subprocess.DEVNULL, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        fast_s = time.perf_counter() - t0
        if fast.returncode != 0:
            print(fast.stdout[-5000:], file=sys.stderr)
            raise SystemExit(f"docs_results ci: the fast layer failed (exit {fast.returncode}).")
        suite, quick = pytest_summary(ci.stdout), pytest_summary(fast.stdout)
        data = {"ci_run_s": round(ci_s, 1), **suite, "fast_layer_s": round(fast_s, 1),
                "fast_layer_pytest_s": quick["pytest_s"], "fast_layer_passed": quick["passed"]}
        write_json(Path(tmp) / CI_FILES[0], {"ci": data}, indent=2)
        return _keep("ci", Path(tmp), [], wall=ci_s + fast_s, machine_info=machine(load), commit=commit,
                     command=CI_COMMAND, files=CI_FILES)


def _keep(name: str, folder: Path, extra: list[str], *, wall: float | None, machine_info: dict, commit: str,
          note: str = "", command: str | None = None, files: list[str] | None = None) -> Path:
    """docs/measurements/NAME/ <- the job's files from `folder`, and meta.json (`command` and `files`: those of a
    job that is not an ffdrake command)."""
    args, keep, _ = JOBS[name] if files is None else ([], files, False)
    dest = RESULTS / name
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for f in keep:
        shutil.copyfile(folder / f, dest / f)
    meta = {"command": command or "ffdrake " + " ".join(args + ["--out", "OUT"] + extra), "date":
            datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "wall_s": None if wall is None else round(wall, 1), "machine": machine_info, "versions": _versions(),
            "commit": commit, "files": keep, **({"note": note} if note else {})}
    write_json(dest / "meta.json", meta, indent=2)
    print(f"docs_results: wrote {dest}" + ("" if wall is None else f" ({wall:.0f} s)"), file=sys.stderr)
    return dest


def imported(name: str, folder: Path, extra: list[str], commit: str) -> Path:
    """docs/measurements/NAME/ from a folder the job's command wrote apart (`--from`): its wall time from the
    folder's compare.json or campaign.json; the machine is this one, the load unknown."""
    wall = None
    for record in ("compare.json", "campaign.json"):
        if (folder / record).exists():
            wall = json.loads((folder / record).read_text()).get("wall_s")
            break
    info = {**machine(0.0), "load_before": None, "load_after": None}
    return _keep(name, folder, extra, wall=wall, machine_info=info, commit=commit,
                 note="Run apart and imported with `scripts/docs_results.py --from` (the date is the import's).")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("job", choices=[*JOBS, "ci", "all"])
    p.add_argument("extra", nargs="*", help="arguments for the ffdrake command (after --)")
    p.add_argument("--from", dest="source", type=Path, help="import the output folder of a run made apart")
    p.add_argument("--commit", help="with --from: the commit the run was made at")
    a = p.parse_args(argv)
    if a.source is not None:
        if a.job in ("all", "ci") or not a.commit:
            p.error("--from takes one ffdrake job and --commit")
        imported(a.job, a.source, a.extra, a.commit)
        return 0
    if a.job == "ci":
        ci_timing()
        return 0
    for name in (JOBS if a.job == "all" else [a.job]):
        run(name, a.extra)
    return 0


if __name__ == "__main__":
    sys.exit(main())
