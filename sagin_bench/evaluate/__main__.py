"""``python -m sagin_bench.evaluate``: score a plan file on a scenario, as JSON or a readable summary."""

from __future__ import annotations

import json
import sys
from collections import Counter

from ..cli import CommandParser
from ..errors import cli_entry, cli_int
from ..plan import load_plan
from ..scenario import load_scenario
from . import Evaluation, evaluate


def summary(ev: Evaluation, scenario_label: str, plan_label: str) -> str:
    """A human-readable summary of one evaluation."""
    epb = "n/a (no bits)" if ev.energy_per_bit_j is None else f"{ev.energy_per_bit_j * 1e6:.4f} uJ/bit"
    eub = "n/a" if ev.energy_per_useful_bit_j is None else f"{ev.energy_per_useful_bit_j * 1e6:.4f} uJ/bit"
    k = len(ev.bits_per_gt)
    lines = [
        f"plan {plan_label} on {scenario_label}",
        f"  energy            {ev.energy_j:,.1f} J over {ev.mission_time_s:.1f} s",
        f"  bits delivered    {sum(ev.bits_per_gt):,.0f}",
        f"  energy per bit    {epb}   (useful bits: {eub})",
        f"  demand (C2)       {round(ev.c2_satisfied_fraction * k)}/{k} GTs satisfied, "
        f"shortfall {ev.c2_shortfall_bits:,.0f} bits",
        f"  C2 feasible       {'yes' if ev.c2_feasible else 'no'}",
        f"  C1, C3-C8 met     {'yes' if ev.other_constraints_met else 'no'}"
        + ("" if ev.other_constraints_met else f"  ({len(ev.violations)} violations)"),
        f"  feasible (C1-C8)  {'yes' if ev.feasible else 'no'}",
    ]
    counts = Counter(v.constraint for v in ev.violations)
    for code, count in sorted(counts.items()):
        first = next(v for v in ev.violations if v.constraint == code)
        lines.append(f"    {code}: {count} (first: UAV {first.uav}, slot {first.slot}, amount {first.amount:.6g})")
    return "\n".join(lines)


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input)."""
    parser = CommandParser(prog="python -m sagin_bench.evaluate", description=__doc__)
    parser.add_argument("--scenario", required=True,
                        help="family name, family TOML path, or sagin-scenario/1 JSON path")
    parser.add_argument("--instance", type=cli_int, default=None,
                        help="instance number (default 0; for a scenario file, must match the file's)")
    parser.add_argument("--plan", required=True, help="sagin-plan/1 file (.json or .npz)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON (docs/formats.md)")
    args = parser.parse_args(argv)
    if args.instance is not None and args.instance < 0:
        parser.error("--instance must be >= 0")
    scenario = load_scenario(args.scenario, args.instance)
    ev = evaluate(scenario, load_plan(args.plan), source=args.plan)
    if args.json:
        json.dump(ev.to_json_dict(), sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(summary(ev, f"{scenario.family} instance {scenario.instance}", args.plan))
    return 0


if __name__ == "__main__":
    sys.exit(main())
