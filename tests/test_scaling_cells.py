"""The scaling series on cells (issue 36): equal cells by position, a family's ``[cells]`` table, and the bound's
demand headroom that calibrates the series' demands against ``dense_gts``."""

from __future__ import annotations

import numpy as np
import pytest

from sagin_bench.bound import demand_headroom, fractional_bound, max_rates_bps
from sagin_bench.errors import ScenarioError
from sagin_bench.scenario import Scenario, load_scenario
from sagin_bench.scenario.cells import cluster_gts
from sagin_bench.scenario.family import load_family
from sagin_bench.scenario.scaling import SERIES_DIR, UAVS_PER_CELL, member_path


def _scaled(sc: Scenario, factor: float) -> Scenario:
    demands = [float(d) * factor for d in sc.gts.demand_bits]
    return sc.model_copy(update={"gts": sc.gts.model_copy(update={"demand_bits": demands})})


def test_balanced_clusters_have_equal_sizes_and_keep_sites_together() -> None:
    rng = np.random.default_rng(3)
    sites = rng.uniform(0, 2000, size=(6, 2))
    points = np.repeat(sites, 8, axis=0) + rng.normal(0, 20, size=(48, 2))      # 6 sites of 8 GTs, 40 m apart
    labels = cluster_gts(points, 3, balanced=True)
    assert np.bincount(labels).tolist() == [16, 16, 16]
    assert all(len(set(labels[8 * s:8 * s + 8].tolist())) == 1 for s in range(6))   # no site split
    odd = cluster_gts(points[:47], 3, balanced=True)
    assert sorted(np.bincount(odd).tolist()) == [15, 16, 16]


@pytest.mark.parametrize("uavs", [4, 8, 32])
def test_every_member_has_a_cell_of_16_gts_per_4_uavs(uavs: int) -> None:
    sc = load_scenario(str(member_path(uavs)), 0)
    assert sc.num_cells == uavs // UAVS_PER_CELL
    assert np.bincount(sc.gt_cells).tolist() == [16] * sc.num_cells
    centres = np.array([np.asarray(sc.gts.positions_m)[np.asarray(sc.gt_cells) == c].mean(axis=0)
                        for c in range(sc.num_cells)])
    assert np.abs(np.asarray(sc.ris_positions_m)[:, :2] - centres).max() <= sc.grid.cell_m   # its RIS at its centre


def test_the_demand_headroom_is_where_the_bound_stops_meeting_the_demands() -> None:
    sc = load_scenario("dense_gts", 0)
    z = demand_headroom(sc)
    rates = max_rates_bps(sc)
    below, above = _scaled(sc, 0.99 * z), _scaled(sc, 1.01 * z)
    assert np.isfinite(fractional_bound(below, rates, np.asarray(below.gts.demand_bits)))
    assert fractional_bound(above, rates, np.asarray(above.gts.demand_bits)) == np.inf


def test_the_series_has_the_headroom_of_dense_gts_at_several_sizes() -> None:
    reference = demand_headroom(load_scenario("dense_gts", 0))
    for uavs in (4, 16):
        assert demand_headroom(load_scenario(str(member_path(uavs)), 0)) == pytest.approx(reference, rel=0.05)


def test_a_family_with_more_cells_than_gts_is_refused_naming_the_key(tmp_path) -> None:
    text = (SERIES_DIR / "scale.toml").read_text().replace("count = 1\n", "count = 17\n")     # 16 GTs
    (tmp_path / "scale.toml").write_text(text)
    with pytest.raises(ScenarioError, match="cells.count"):
        load_family(str(tmp_path / "scale.toml"))
