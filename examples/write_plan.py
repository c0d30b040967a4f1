"""Write a sagin-plan/1 plan with the library, the way your own solver would.

The strategy is deliberately plain: UAV j flies one cell per slot toward GT j mod K and stays
there; in slot n every UAV votes for GT n mod K (round-robin TDMA) and recommends the RIS phases
that align the cascaded link from its own antenna to that GT; the slot lasts the mid duration,
raised where M4 requires. Score the result with ``python -m sagin_bench.evaluate``.

    python examples/write_plan.py --scenario dense_gts --instance 0 --out plan.json
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from sagin_bench.errors import ArgumentParser, cli_entry, cli_int
from sagin_bench.physics.kinematics import (
    apply_moves,
    fleet_slot_duration_s,
    nearest_cells,
    step_lengths_m,
    step_toward,
)
from sagin_bench.physics.ris import aligned_slopes_rad, linear_phases_rad
from sagin_bench.plan import Plan, save_plan
from sagin_bench.scenario import load_scenario
from sagin_bench.system import SystemModel


def write_plan(family: str, instance: int | None) -> Plan:
    """Build the plan described in the module docstring."""
    sc = load_scenario(family, instance)
    model = SystemModel.build(sc)
    g, u = sc.grid, sc.uavs
    j, k = sc.num_uavs, sc.num_gts
    target = nearest_cells(model.gt_m[torch.arange(j) % k, :2], g.nx, g.ny, g.cell_m)
    centre_ma = int(torch.linalg.vector_norm(model.ma_offsets_m, dim=-1).argmin())
    cells, levels = torch.tensor(u.start_cells), torch.tensor(u.start_levels)
    out = {key: [] for key in ("cells", "levels", "slot_s", "ma", "votes", "phases")}
    out["cells"].append(cells)
    out["levels"].append(levels)
    for n in range(sc.num_slots):
        hor, ver = step_toward(cells, levels, target, levels)     # one cell per slot, x or y first
        new_cells, new_levels = apply_moves(cells, levels, hor, ver, g.nx, g.ny,
                                            g.level_min, g.level_max)
        step_h, step_v = step_lengths_m(model.positions_m(cells, levels), model.positions_m(new_cells, new_levels))
        mid = torch.full((j,), 0.5 * (u.slot_min_s + u.slot_max_s), dtype=torch.float64)
        t = fleet_slot_duration_s(mid, step_h, step_v, u.vmax_h_mps, u.vmax_v_mps)
        served = n % k
        fleet = model.uav_links(model.positions_m(new_cells, new_levels), torch.full((j,), centre_ma))
        slopes = aligned_slopes_rad(fleet.g_ur, model.g_rg.select(torch.tensor(served)))
        phases = linear_phases_rad(slopes, model.ris)
        cells, levels = new_cells, new_levels
        for key, value in (("cells", cells), ("levels", levels), ("slot_s", t), ("ma", torch.full((j,), centre_ma)),
                           ("votes", torch.full((j,), served)), ("phases", phases)):
            out[key].append(value)
    arrays = {key: torch.stack(values).numpy() for key, values in out.items()}
    arrays["slot_s"] = np.asarray(arrays["slot_s"], dtype=np.float64)
    return Plan(**arrays, solver="examples/write_plan.py", meta={"family": sc.family, "instance": sc.instance})


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point; bad arguments are one line on stderr and exit status 2, as in the package's own tools."""
    parser = ArgumentParser(prog="examples/write_plan.py", description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="dense_gts", help="family name, family TOML or sagin-scenario/1 JSON")
    parser.add_argument("--instance", type=cli_int, default=None, help="instance number (default 0)")
    parser.add_argument("--out", required=True, help="output path, .json or .npz")
    args = parser.parse_args(argv)
    if Path(args.out).suffix not in (".json", ".npz"):
        parser.error(f"--out {args.out}: must end in .json or .npz")
    save_plan(write_plan(args.scenario, args.instance), args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
