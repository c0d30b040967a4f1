"""The C2 status of each scored instance from the records: a witness plan, the bound's infeasibility, or unknown."""

import pandas as pd

from sagin_bench.satisfiability import (
    SATISFIABLE,
    UNKNOWN,
    UNSATISFIABLE,
    instance_ranges,
    instance_satisfiability,
    satisfiability_line,
)


def _run(instance: int, solver: str, c2: float, feasible: bool = True, epb: float = 1e-5, status: str = "ok",
         meetable: bool = True) -> dict:
    return {"family": "f", "instance": instance, "solver": solver, "seed": 0, "status": status, "feasible": feasible,
            "c2_satisfied_fraction": c2, "energy_per_bit_j": epb, "bound_demands_meetable": meetable}


def test_status_per_instance_cites_the_cheapest_c2_feasible_run() -> None:
    df = pd.DataFrame([
        _run(0, "patrol", 1.0, epb=3e-5), _run(0, "sca_oracle", 1.0, epb=2e-5), _run(0, "random", 0.5, epb=1e-5),
        _run(1, "sca_oracle", 1.0, feasible=False), _run(1, "tour", 1.0, status="failed"), _run(1, "hover", 0.9),
        _run(2, "sca_oracle", 0.8, meetable=False),
    ])
    table = instance_satisfiability(df).set_index("instance")
    assert table.loc[0, "c2_status"] == SATISFIABLE and table.loc[0, "c2_witness"] == "sca_oracle seed 0"
    assert table.loc[1, "c2_status"] == UNKNOWN          # an infeasible or failed run proves nothing
    assert table.loc[2, "c2_status"] == UNSATISFIABLE and table.loc[2, "c2_witness"] == ""
    line = satisfiability_line(df)
    assert line.startswith("C2 satisfiability (1 proven satisfiable, 1 proven unsatisfiable, 1 unknown)")
    assert "proven satisfiable by `sca_oracle seed 0` on instance 0;" in line


def test_the_line_names_each_status_and_witness_once_with_its_instances() -> None:
    df = pd.DataFrame([_run(i, "sca_oracle", 1.0) for i in (0, 1, 2, 4)] + [_run(3, "hover", 0.5)])
    line = satisfiability_line(df)
    assert line.count("`sca_oracle seed 0`") == 1 and "on instances 0–2, 4" in line
    assert instance_ranges([5, 1, 2, 3, 9]) == "1–3, 5, 9"


def test_records_without_the_bound_column_are_never_proven_unsatisfiable() -> None:
    df = pd.DataFrame([_run(0, "hover", 0.5)]).drop(columns="bound_demands_meetable")
    assert instance_satisfiability(df)["c2_status"].tolist() == [UNKNOWN]
