"""`ffdrake tune SCENARIO --out FILE`: gains K, D, D_n and the bound sigma_0 of Q proposed for the scenario's robot
at its start (ffdrake.tuning, docs/tuning.md), written into a copy of the scenario."""

from __future__ import annotations

from pathlib import Path

from ffdrake.commands import add_output_arguments, print_result
from ffdrake.console import quantity, significant, table
from ffdrake.errors import UsageError


def register(sub) -> None:
    from ffdrake import tuning
    p = sub.add_parser("tune", help="propose gains and sigma_0 for a scenario's robot and write them into a copy")
    p.add_argument("scenario", help="scenario YAML file (or a packaged name, e.g. paper_sec7)")
    p.add_argument("--out", required=True, help="the scenario file to write (the input with gains and sigma_0 "
                                                "replaced)")
    p.add_argument("--bandwidth", type=float, default=tuning.DEFAULT_BANDWIDTH_RAD_S, metavar="RAD_S",
                   help=f"closed-loop bandwidth w [rad/s] of every direction (default "
                        f"{tuning.DEFAULT_BANDWIDTH_RAD_S:g}); lowered if the control rate cannot hold it")
    p.add_argument("--damping-ratio", type=float, default=tuning.DEFAULT_DAMPING_RATIO, metavar="ZETA",
                   help=f"damping ratio of every direction, at least (default {tuning.DEFAULT_DAMPING_RATIO:g}: "
                        "critical)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from pydrake.common.yaml import yaml_dump_typed

    from ffdrake import tuning
    from ffdrake.commands import checked_option, output_file
    from ffdrake.scenario import GainsConfig, initial_state, load_scenario, scenario_robot_model, with_changes
    w = checked_option("--bandwidth", tuning.check_bandwidth, args.bandwidth)
    zeta = checked_option("--damping-ratio", tuning.check_damping_ratio, args.damping_ratio)
    s = load_scenario(args.scenario)
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise UsageError(f"--out {out} exists; give --overwrite or another --out.")
    out = output_file(out)
    controller, plant = scenario_robot_model(s, "controller"), scenario_robot_model(s)
    q0 = initial_state(s, plant).q
    g = tuning.propose_gains(controller, q0, w, zeta, s.control_rate_hz)
    sig = tuning.propose_sigma_0(plant, q0, seed=s.seed)
    tuned = with_changes(s, gains=GainsConfig(**vars(g.gains)), sigma_0=sig.sigma_0)
    lines = explanation(args.scenario, g, sig)
    out.write_text("".join(f"# {line}\n" for line in lines) + yaml_dump_typed(tuned))
    print_result(args, proposal_table(g, sig) + f"\nwritten to {out} (why: its header comments)",
                 {"out": str(out), "gains": vars(g.gains), "bandwidth_rad_s": g.bandwidth_rad_s,
                  "requested_bandwidth_rad_s": g.requested_bandwidth_rad_s, "lowered": g.lowered,
                  "damping_ratio": g.damping_ratio, "rate_hz": g.rate_hz, "sampling_ratio": g.sampling_ratio,
                  "sigma_min_q0": sig.sigma_min_q0, "sigma_min_percentile": sig.sigma_min_percentile,
                  "percentile": sig.percentile, "sigma_0": sig.sigma_0})
    return 0


def proposal_table(g, sig) -> str:
    """What `tune` proposes (g: tuning.GainProposal, sig: tuning.Sigma0Proposal), one quantity a row with its unit
    and where it comes from."""
    k = g.gains
    rate = f"at {g.rate_hz:g} Hz" if g.rate_hz else "continuous control (no sampling bound)"
    bw = f"lowered from {g.requested_bandwidth_rad_s:g} rad/s" if g.lowered else "as requested"
    return table(["quantity", "value", "from"], [
        ["bandwidth w", quantity(g.bandwidth_rad_s, "rad/s"), bw],
        ["damping ratio zeta", f"{g.damping_ratio:g}", "as requested"],
        ["K_t", quantity(k.K_t, "N/m"), "w^2 m_max (translation)"],
        ["K_r", quantity(k.K_r, "N m/rad"), "w^2 m_max (rotation)"],
        ["D_t", quantity(k.D_t, "N s/m"), "2 zeta w m_max (translation)"],
        ["D_r", quantity(k.D_r, "N m s/rad"), "2 zeta w m_max (rotation)"],
        ["D_n", quantity(k.D_n, "N m s/rad"), "w lambda_max(M_n)"],
        ["dt lambda_max(M^-1 D)", significant(g.sampling_ratio), rate],
        ["sigma_min(Jhat_m) at q0", significant(sig.sigma_min_q0), ""],
        [f"its {sig.percentile:g}th percentile", significant(sig.sigma_min_percentile),
         f"{sig.samples} draws within {sig.spread_deg:g} deg of q0 (seed {sig.seed})"],
        ["sigma_0", significant(sig.sigma_0), f"{sig.fraction:g} x the smaller"]])


def explanation(source: str, g, sig) -> list[str]:
    """What `tune` chose and why, a few lines (g: tuning.GainProposal, sig: tuning.Sigma0Proposal)."""
    from ffdrake.tuning import SAMPLING_RATIO_TARGET

    def ev(x) -> str:
        return "[" + ", ".join(f"{v:.4g}" for v in x) + "]"

    i, k = g.inertia, g.gains
    rate = f"{g.rate_hz:g} Hz" if g.rate_hz else "continuous control (no sampling bound)"
    if g.lowered:
        bw = (f"bandwidth {g.bandwidth_rad_s:.4g} rad/s (requested {g.requested_bandwidth_rad_s:g} rad/s gives "
              f"dt * lambda_max(M^-1 D) = {g.requested_sampling_ratio:.3g} at {rate}: lowered to reach "
              f"{SAMPLING_RATIO_TARGET:g})")
    else:
        bw = f"bandwidth {g.bandwidth_rad_s:g} rad/s as requested"
    return [
        f"ffdrake tune {source}: effective inertias at q0 (eigenvalues of M_e's blocks and of M_n, (28)): "
        f"translational {ev(i.translational)} kg, rotational {ev(i.rotational)} kg m^2, null space "
        f"{ev(i.nullspace)} kg m^2",
        f"{bw}, damping ratio {g.damping_ratio:g}: K = w^2 m_max, D = 2 zeta w m_max per group, D_n = w "
        f"lambda_max(M_n)",
        f"gains: K_t {k.K_t:.4g} N/m, K_r {k.K_r:.4g} N m/rad, D_t {k.D_t:.4g} N s/m, D_r {k.D_r:.4g} N m s/rad, "
        f"D_n {k.D_n:.4g} N m s/rad; dt * lambda_max(M^-1 D) = {g.sampling_ratio:.3g} at {rate}",
        f"sigma_min(Jhat_m) at q0 {sig.sigma_min_q0:.4g}, its {sig.percentile:g}th percentile within "
        f"+-{sig.spread_deg:g} deg of q0 {sig.sigma_min_percentile:.4g} ({sig.samples} draws, seed {sig.seed}): "
        f"sigma_0 = {sig.fraction:g} x the smaller = {sig.sigma_0:.4g}",
    ]
