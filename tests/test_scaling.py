"""The scaling series (issue 27): the size rule, the oracles' size refusal and their anytime curves."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sagin_bench import scaling_report
from sagin_bench.errors import ScenarioError
from sagin_bench.scenario import load_family, load_scenario, make_instance
from sagin_bench.scenario.family import family_from_dict, family_job_size
from sagin_bench.scenario.scaling import SIZES, main, member_path, tiling
from sagin_bench.scenario.size import MAX_JOB_BYTES
from sagin_bench.solver import WORK_DIR_ENV, load_solver
from solvers.oracle import ANYTIME_FORMAT, OracleSizeError, sca_stage_cache

from .test_oracle import oracle_scenario


def test_the_committed_members_are_what_the_size_rule_writes() -> None:
    assert main(["write", "--check"]) == 0


def test_every_member_keeps_gt_density_demand_per_uav_and_one_uav_per_tile() -> None:
    densities, demand_per_uav = [], []
    for j in SIZES:
        spec = load_family(str(member_path(j))).spec
        g, cols = spec.grid, tiling(j)[0]
        area = (g.nx - 1) * g.cell_m * (g.ny - 1) * g.cell_m
        densities.append(spec.gts.count / area)
        demand_per_uav.append(spec.gts.count * (spec.gts.demand.low_bits + spec.gts.demand.high_bits) / 2 / j)
        assert (spec.uavs.count, spec.name, spec.slots) == (j, f"scale_j{j}", 100)
        cells = make_instance(load_family(str(member_path(j))), 0).uavs.start_cells if j <= 16 else None
        if cells is not None:                      # the start block: one UAV per tile, at its centre
            tiles = {(x // 31, y // 31) for x, y in cells}
            assert len(tiles) == j and all(x % 31 == 15 and y % 31 == 15 for x, y in cells)
            assert max(x for x, _ in cells) // 31 == cols - 1
    np.testing.assert_allclose(densities, densities[0], rtol=1e-12)
    np.testing.assert_allclose(demand_per_uav, 4 * 4.5e8, rtol=1e-12)


def test_a_size_that_is_not_a_power_of_two_is_refused_naming_j() -> None:
    for bad in (0, 3, 2048, True):
        with pytest.raises(ScenarioError, match="J"):
            tiling(bad)


def test_the_largest_member_loads_and_only_the_oracles_refuse_it() -> None:
    """scale_j128 is far above the oracles' size cap: it loads (job_size_cap = "oracles") where an ordinary family
    of its sizes is refused, and both oracles refuse its jobs before allocating anything."""
    family = load_family(str(member_path(128)))
    assert family_job_size(family.spec).memory_bytes > 10 * MAX_JOB_BYTES
    raw = {**family.spec.model_dump(), "job_size_cap": "family"}
    with pytest.raises(ScenarioError, match="<sizes>"):
        family_from_dict(raw, "scale_j128 as an ordinary family", "scale")
    sc = load_scenario(str(member_path(128)), 0)
    assert (sc.num_uavs, sc.num_gts) == (128, 512)
    for name in ("sca_oracle", "nlp_oracle"):           # one-cell models: its 32 cells (M25) refused first
        with pytest.raises((OracleSizeError, ValueError), match="did not start"):
            load_solver(name).solve(sc, 0, "smoke")


def _points(result) -> list[list]:
    trace = json.loads(result.info.extra["anytime"])
    assert trace["format"] == ANYTIME_FORMAT == scaling_report.ANYTIME_FORMAT     # what the report reads
    times = [p[0] for p in trace["points"]]
    assert times == sorted(times) and 0 < times[-1] <= trace["total_s"]
    return trace


def test_the_anytime_curve_ends_at_the_returned_plan_and_a_cached_stage_keeps_its_time(tmp_path, monkeypatch):
    """Every candidate is a point; the best of them is the returned plan; nlp_oracle after sca_oracle reuses the
    stage from the work folder and its curve starts with the stage's points at their original times."""
    monkeypatch.setenv(WORK_DIR_ENV, str(tmp_path))
    sca_stage_cache.cache_clear()
    sc = oracle_scenario()
    sca = load_solver("sca_oracle").solve(sc, 0, "smoke")
    sca_stage_cache.cache_clear()                                   # a fresh process: only the folder is left
    nlp = load_solver("nlp_oracle").solve(sc, 0, "smoke")
    sca_stage_cache.cache_clear()
    assert nlp.info.extra["sca_stage_cached"] == 1
    first, second = _points(sca), _points(nlp)
    n = len(first["points"])           # the stage's points, at their times in the stage plus this job's setup
    assert [p[1:] for p in second["points"][:n]] == [p[1:] for p in first["points"]]
    np.testing.assert_allclose(np.diff([p[0] for p in second["points"][:n]]), np.diff([p[0] for p in first["points"]]),
                               atol=2e-3)
    assert len(second["points"]) == len(first["points"]) + 1
    assert second["total_s"] >= first["points"][-1][0] and second["points"][-1][0] >= first["points"][-1][0]
    # the reused stage's time is counted, not the few milliseconds of loading it
    assert second["total_s"] > nlp.info.wall_time_s + 0.5 * first["points"][-1][0] - 1e-3

    def key(p):
        return (-p[1], p[2], math.inf if p[3] is None else p[3])

    best = min(second["points"], key=key)
    from sagin_bench.evaluate import evaluate

    ev = evaluate(sc, nlp.plan)
    assert best[1] == int(ev.c2_feasible) and best[3] == pytest.approx(ev.energy_per_bit_j, rel=1e-9)
