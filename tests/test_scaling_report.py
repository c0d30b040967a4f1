"""The scaling study's page (issue 27) on hand-made records: the exponent fit, quality at equal budgets from the
oracles' anytime curves, did-not-finish sizes, amortised training, the paired crossover and the sentence it supports."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from sagin_bench.errors import InputError
from sagin_bench.results import ResultStore
from sagin_bench.scaling_report import (
    TRAINING_COLUMNS,
    TRAINING_FILE,
    at_budget,
    crossovers,
    fit_power_law,
    instance_outcomes,
    overtaking_sizes,
    prepared,
    write_scaling_report,
)

from .synthetic_records import failed, record


def test_the_fit_recovers_a_toy_power_law_and_its_interval_covers_the_exponent() -> None:
    sizes = np.array([4, 8, 16, 32, 64, 128], dtype=float)
    exact = fit_power_law(sizes, 0.3 * sizes ** 1.5)
    assert exact.exponent == pytest.approx(1.5, abs=1e-12) and exact.prefactor == pytest.approx(0.3, rel=1e-12)
    assert exact.r2 == pytest.approx(1.0) and exact.ci_high - exact.ci_low < 1e-6 and exact.points == 6
    noisy = 0.3 * sizes ** 1.5 * np.exp(np.random.default_rng(0).normal(0.0, 0.2, len(sizes)))
    fit = fit_power_law(sizes, noisy)
    assert fit.ci_low < 1.5 < fit.ci_high and 0.9 < fit.r2 < 1.0 and fit.ci_high - fit.ci_low > 0.05
    two = fit_power_law([4, 8, math.nan, 16], [1.0, 4.0, 2.0, -1.0])   # the NaN size and the negative cost drop out
    assert two.exponent == pytest.approx(2.0) and two.points == 2 and math.isnan(two.ci_low) and math.isnan(two.r2)
    assert fit_power_law([4, 4], [1.0, 2.0]) is None and fit_power_law([], []) is None


def _anytime(points: list[list[float]], total_s: float) -> str:
    return json.dumps({"format": "sagin-anytime/1", "total_s": total_s, "points": points})


def _records() -> list[dict]:
    """J = 4, 8, 16. sca_oracle: at 4 a plan of gap 1.5 at 0.5 s, 1.2 at 5 s; at 8 gap 1.6 at 2 s, 1.2 at 20 s;
    refuses 16. patrol: gap 1.4 in 0.1 J/4 s. tour: gap 1.5 in 3 s, timed out at 16. neurcomm: gap 1.6 at 4,
    1.3 at 8 and 16, 0.05 s inference."""
    rows = []
    for j in (4, 8, 16):
        fam = {"family": f"scale_j{j}"}
        for i in range(6):
            rows.append(record("patrol", i, epb=1.4e-5, solver_wall_time_s=0.1 * j / 4, **fam))
            rows.append(failed("tour", i, error="timed out after 1800 s (--job-timeout); the solver was stopped",
                               wall_time_s=1800.0, **fam) if j == 16 else
                        record("tour", i, epb=1.5e-5, solver_wall_time_s=3.0, **fam))
            rows.append(record("neurcomm", i, epb=1.6e-5 if j == 4 else 1.3e-5, solver_wall_time_s=0.05,
                               solver_family="marl", **fam))
            if j == 16:
                rows.append(failed("sca_oracle", i, error="OracleSizeError: did not start: one sca_oracle job on "
                                   "this instance would need 40 GB", **fam))
                continue
            first, total = (0.5, 5.0) if j == 4 else (2.0, 20.0)
            trace = _anytime([[first, 1, 0.0, 1.5e-5 if j == 4 else 1.6e-5], [total, 1, 0.0, 1.2e-5]], total)
            rows.append(record("sca_oracle", i, epb=1.2e-5, solver_wall_time_s=0.01, solver_anytime=trace,
                               solver_family="model-based", **fam))
    return rows


def _training() -> pd.DataFrame:
    return pd.DataFrame([{"family": f"scale_j{j}", "uavs": j, "method": "neurcomm", "env_steps": 1000 // j,
                          "uav_steps": 1000, "updates": 2, "episodes": 1, "wall_time_s": 100.0 * j, "device": "cpu",
                          "threads": 1, "git_commit": "c", "policy": f"agents/checkpoints/scale_j{j}__neurcomm.pt"}
                         for j in (4, 8, 16)], columns=list(TRAINING_COLUMNS))


def test_quality_at_a_budget_takes_the_oracles_best_plan_by_then_and_amortises_training() -> None:
    runs = prepared(pd.DataFrame(_records()), _training())
    assert runs[runs["solver"] == "sca_oracle"].groupby("uavs")["seconds"].first().to_dict() == {4: 5.0, 8: 20.0,
                                                                                                 16: 0.5}
    one = at_budget(runs, 1.0, 1000).set_index(["uavs", "solver"])
    assert one.loc[(4, "sca_oracle"), "gap_mean"] == pytest.approx(1.5)        # its first plan, at 0.5 s
    assert one.loc[(8, "sca_oracle"), ["planned", "feasible_share"]].tolist() == [0.0, 0.0]  # nothing by 1 s
    assert one.loc[(8, "sca_oracle"), "shortfall_mean"] == 1.0
    assert one.loc[(8, "neurcomm + training"), "feasible_share"] == 1.0         # 800 s / 1000 + 0.05 s
    assert one.loc[(16, "neurcomm + training"), "feasible_share"] == 0.0        # 1.6 s + 0.05 s > 1 s
    hundred = at_budget(runs, 100.0, 1000).set_index(["uavs", "solver"])
    assert hundred.loc[(8, "sca_oracle"), "gap_mean"] == pytest.approx(1.2)
    assert overtaking_sizes(instance_outcomes(runs, 1.0, 1000), amortised=False) == [8, 16]
    assert overtaking_sizes(instance_outcomes(runs, 1.0, 1000), amortised=True) == [8]
    assert overtaking_sizes(instance_outcomes(runs, 100.0, 1000), amortised=False) == [16]


def test_the_crossover_is_a_paired_verdict_that_needs_six_instances_to_decide() -> None:
    runs = prepared(pd.DataFrame(_records()), _training())
    six = crossovers(instance_outcomes(runs, 1.0, 1000), amortised=True)
    assert six[4].winner == "sca_oracle" and six[4].deciding.criterion == "energy_per_bit"     # gap 1.5 vs 1.6
    assert six[8].winner == "neurcomm + training" and six[8].deciding.criterion == "c2_feasible_share"
    assert six[16].winner is None and six[16].equal == 6          # neither has a plan by 1 s: nothing to tell
    five = crossovers(instance_outcomes(runs[runs["instance"] < 5], 1.0, 1000), amortised=True)
    assert five[8].better == 5 and five[8].winner is None        # 5 of 5 the same way: Wilcoxon p = 0.0625


def test_the_page_from_synthetic_records(tmp_path) -> None:
    results, docs = tmp_path / "records", tmp_path / "docs"
    ResultStore(results).append(_records())
    _training().to_csv(results / TRAINING_FILE, index=False)
    page = write_scaling_report(results, docs).read_text(encoding="utf-8")
    assert (docs / "scaling" / "cost.png").stat().st_size > 1000 and (docs / "scaling" / "quality.png").is_file()
    # J = 8 at 1 s: the oracle's first plan comes at 2 s; J = 16: the oracle was refused; at 10 s J = 8 has its plan
    rows = {tuple(c.strip() for c in line.strip("|").split("|")[:2]): line for line in page.splitlines()
            if line.startswith("| ") and line.count("|") == 6}                 # the overtake tables' rows
    assert rows[("1 s", "inference")] == "| 1 s | inference | – | from J = 8 on | at J = 4 |"
    assert rows[("1 s", "+ training")] == "| 1 s | + training | – | at J = 8 | at J = 4 |"
    # at 10 s training changes no verdict: one row says so
    assert rows[("10 s", "inference (= + training)")] == ("| 10 s | inference (= + training) | at J = 8 | "
                                                          "from J = 16 on | at J = 4 |")
    assert ("10 s", "+ training") not in rows
    assert "| none | final plans | – | from J = 16 on | at J = 4, 8 |" in page               # against the oracle
    assert "Where the best learned solver beats the best heuristic, paired by instance;" in page
    assert "| none | final plans | from J = 8 on | – | at J = 4 |" in page                 # against the heuristic
    assert "| 4 | none | neurcomm | patrol | loses | energy per bit |" in page
    # the budgets that give one verdict share a row; the amortised verdict has its own only where it differs
    assert ("| 8 | 1 s | neurcomm | sca_oracle | wins | C2-feasible share | +100.0 points (+100.0 to +100.0) | "
            "0.031 | 6 / 0 |") in page and "learned above / below (of 6) |" in page
    assert "| 4 | 10 s, 100 s, none | neurcomm | sca_oracle | loses | energy per bit | +33.3 %" in page
    assert "| 16 | 1 s + training | neurcomm + training | sca_oracle | no significant difference |" in page
    assert "| 8 | 1 s + training |" not in page
    # refused sizes are a sentence, not rows; every row has 6 runs, said once
    assert "Every row has 6 runs. `sca_oracle` refused from J = 16 on (over its size cap)." in page
    assert "| 16 | sca_oracle |" not in page and "Every policy: method neurcomm; device cpu; threads 1." in page
    fit_rows = {line.split(" | ")[0].strip("| "): line for line in page.splitlines() if line.startswith("| ")}
    assert "1.00 (1.00–1.00), R² 1.000, 3 sizes" in fit_rows["patrol"]        # 0.1, 0.2, 0.4 s
    assert fit_rows["sca_oracle"].split(" | ")[2] == "2.00, 2 sizes" and fit_rows["sca_oracle"].endswith("| dnf |")
    assert "1.00 (1.00–1.00), R² 1.000, 3 sizes" in fit_rows["neurcomm training"]
    assert fit_rows["tour"].endswith("| 3 | 3 | dnf |")
    assert "| 16 | tour | did not finish (timed out, ran ≥ 1.8e+03 s) | – | – | – | – |" in page
    assert "| 8 | neurcomm | 100% | 0.0% | 13.000 | 1.30 | = |" in page          # its seconds: the cost table's
    # one row per size: the oracle under each budget, then each other solver family's best
    assert ("| 8 | sca_oracle: no plan by then | sca_oracle: 100%, 0.0%, 1.60 | sca_oracle: 100%, 0.0%, 1.20 | "
            "patrol: 100%, 0.0%, 1.40 | neurcomm: 100%, 0.0%, 1.30 | = |") in page
    # a solver family's cell is said once where every budget gives it, else per group of budgets
    assert ("| 16 | sca_oracle: did not finish | sca_oracle: did not finish | sca_oracle: did not finish | "
            "patrol: 100%, 0.0%, 1.40 | neurcomm: 100%, 0.0%, 1.30 | 1 s: neurcomm + training: no plan by then; "
            "10 s, 100 s: neurcomm + training: 100%, 0.0%, 1.30 |") in page
    assert "all from commit" in page


def test_a_record_whose_anytime_curve_is_not_one_is_refused_naming_the_column(tmp_path) -> None:
    rows = _records()
    first = next(i for i, r in enumerate(rows) if "solver_anytime" in r)
    rows[first] = {**rows[first], "solver_anytime": '{"format": "other"}'}
    with pytest.raises(InputError, match="solver_anytime"):
        prepared(pd.DataFrame(rows), _training())
