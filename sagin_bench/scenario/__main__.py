"""``python -m sagin_bench.scenario``: list families, show an instance (sagin-scenario/1), print its physics figures."""

from __future__ import annotations

import json
import sys

from ..cli import CommandParser
from ..errors import cli_entry, cli_int
from . import family_names, load_family, load_scenario
from .model import Scenario, scenario_job_size
from .size import MAX_JOB_BYTES, MAX_JOB_SECONDS


def _show_text(sc: Scenario) -> str:
    g, u, r = sc.grid, sc.uavs, sc.ris
    size = scenario_job_size(sc)
    demand = sc.gts.demand_bits
    over = size.memory_bytes > MAX_JOB_BYTES or size.seconds > MAX_JOB_SECONDS   # its family's job_size_cap: oracles
    return "\n".join([
        f"{sc.family} instance {sc.instance}: J = {u.count} UAVs, K = {sc.num_gts} GTs, N = {sc.slots} slots",
        f"  grid      {g.nx} x {g.ny} cells of {g.cell_m} m, levels {g.level_min}..{g.level_max} x {g.level_m} m",
        f"  slots     t in [{u.slot_min_s}, {u.slot_max_s}] s, V_max {u.vmax_h_mps} / {u.vmax_v_mps} m/s",
        f"  RIS       {r.rows} x {r.cols} at {r.position_m} m, a_RIS = {r.amplitude}",
        f"  antenna   Q = {sc.num_ma_positions}, xi = {sc.radio.xi:.6g}, "
        f"LoS a = {sc.radio.los_a}, b = {sc.radio.los_b}",
        f"  demands   {min(demand):,.0f} .. {max(demand):,.0f} bits",
        f"  R_comm    {sc.comm_radius_m} m",
        f"  size      {size.text()} per job (estimate for the costliest solver, the oracles; accepted up to "
        f"{MAX_JOB_BYTES / 1e9:.3g} GB and {MAX_JOB_SECONDS:g} s" + ("; over them: the oracles refuse it beyond "
                                                                     "the memory cap)" if over else ")"),
        "  (--json prints the complete sagin-scenario/1 document)",
    ])


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input)."""
    parser = CommandParser(prog="python -m sagin_bench.scenario", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the shipped families")
    for name, text in (("show", "print one resolved instance"), ("stats", "link budget, demand scale, graph degree")):
        p = sub.add_parser(name, help=text)
        p.add_argument("scenario", help="family name, family TOML path, or sagin-scenario/1 JSON path")
        p.add_argument("--instance", type=cli_int, default=None, help="instance number (default 0)")
        p.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.command == "list":
        for name in family_names():
            print(f"{name:15s} {load_family(name).spec.description}")
        return 0
    if args.instance is not None and args.instance < 0:
        parser.error("--instance must be >= 0")
    sc = load_scenario(args.scenario, args.instance)
    if args.command == "show":
        print(json.dumps(sc.to_json_dict(), indent=2) if args.json else _show_text(sc))
        return 0
    from ..scenario_stats import scenario_stats  # above the scenario package: it builds on the system model

    stats = scenario_stats(sc)
    print(json.dumps(stats, indent=2) if args.json else _stats_text(stats))
    return 0


def _stats_text(stats: dict) -> str:
    b, d = stats["link_budget"], stats["demand"]
    lines = [
        f"{stats['family']} instance {stats['instance']} (medians over GTs; one UAV, lowest level, RIS aligned)",
        f"  overhead     rate {b['overhead_rate_bps'] / 1e6:8.3f} Mbit/s   direct gain {b['overhead_direct_gain']:.3e}"
        f"   cascaded p|h|^2 {b['overhead_cascaded_gain']:.3e}",
        f"  300 m off    rate {b['offset_rate_bps'] / 1e6:8.3f} Mbit/s   direct gain {b['offset_direct_gain']:.3e}"
        f"   cascaded p|h|^2 {b['offset_cascaded_gain']:.3e}"
        f"   (no RIS: {b['offset_rate_no_ris_bps'] / 1e6:.3f} Mbit/s)",
        f"  demand       mission {d['mission_time_s']:.0f} s x overhead rate x C / K = "
        f"{d['per_gt_share_bits'] / 1e6:.2f} Mbit per GT; mean D_k = {d['mean_demand_bits'] / 1e6:.2f} Mbit "
        f"(ratio {d['demand_to_share']:.2f})",
    ]
    for g in stats["graph"]:
        lines.append(f"  graph ({g['motion']:6s}) mean degree {g['mean_degree']:.2f}, "
                     f"empty in {g['empty_fraction']:.0%} of slots, complete in {g['complete_fraction']:.0%}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
