"""Families: every one validates, instances are seeded, ablations share instances, parameters are as specified."""

import json
import math

import numpy as np
import pytest

from sagin_bench.scenario import family_names, load_family, load_scenario, make_instance, save_scenario_file
from sagin_bench.scenario.model import load_scenario_file
from sagin_bench.scenario_stats import graph_degree, link_budget

FAMILIES = ["deep_urban", "dense_gts", "fixed_antenna", "no_ris", "paper", "sparse_wide", "swarm"]


def test_shipped_families() -> None:
    assert family_names() == FAMILIES


@pytest.mark.parametrize("name", FAMILIES)
def test_every_family_validates_and_round_trips(name: str, tmp_path) -> None:
    for instance in range(3):
        sc = load_scenario(name, instance)
        assert sc.family == name and sc.instance == instance
        path = tmp_path / f"{name}_{instance}.json"
        save_scenario_file(sc, path)
        assert load_scenario_file(path) == sc


@pytest.mark.parametrize("name", FAMILIES)
def test_instances_are_seeded(name: str) -> None:
    fam = load_family(name)
    a, b, c = make_instance(fam, 1), make_instance(fam, 1), make_instance(fam, 2)
    assert a == b
    assert a.gts.positions_m != c.gts.positions_m


@pytest.mark.parametrize(("ablation", "base"), [("no_ris", "deep_urban"), ("fixed_antenna", "dense_gts")])
def test_ablations_share_instances_with_their_base(ablation: str, base: str) -> None:
    for i in range(3):
        a, b = load_scenario(ablation, i), load_scenario(base, i)
        assert a.gts == b.gts and a.uavs == b.uavs
    assert load_scenario("no_ris").ris.amplitude == 0.0
    assert load_scenario("fixed_antenna").antenna.offsets_m == [[0.0, 0.0]]


def test_paper_parameters_exactly() -> None:
    sc = load_scenario("paper", 0)
    assert (sc.num_uavs, sc.num_gts, sc.slots, sc.num_ris_elements, sc.num_ma_positions) == (10, 6, 60, 256, 9)
    assert sc.grid.model_dump() == {"nx": 100, "ny": 100, "cell_m": 10.0, "level_m": 2.0,
                                    "level_min": 30, "level_max": 100}
    assert sc.uavs.start_cells == [[0, 0]] * 10 and sc.uavs.start_levels == [30] * 10
    assert sc.uavs.final_cells == [[99, 99]] * 10 and not sc.uavs.final_required
    assert sc.ris.position_m == [500.0, 500.0, 100.0]
    assert sc.ris.row_spacing_m == sc.ris.col_spacing_m == 0.05
    assert sc.radio.noise_psd_w_per_hz == pytest.approx(1.2589e-20, rel=1e-4)   # -169 dBm/Hz
    assert sc.radio.xi == pytest.approx(1.9953, rel=1e-4)                      # 10^0.3
    assert (sc.radio.los_a, sc.radio.los_b, sc.comm_radius_m) == (9.61, 0.16, 10.0)
    assert sc.gts.demand_bits == [512000.0] * 6
    # M8: offsets {-D, 0, D}^2, x fastest from (-D, -D), D = lambda / 2
    d = 0.05
    assert np.allclose(sc.antenna.offsets_m[:4], [[-d, -d], [0, -d], [d, -d], [-d, 0]])
    assert sc.antenna.offsets_m[4] == [0.0, 0.0]


def test_paper_json_is_complete_and_si(capsys) -> None:
    from sagin_bench.scenario.__main__ import main

    assert main(["show", "paper", "--instance", "0", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "sagin-scenario/1"
    assert set(doc) == {"format", "family", "instance", "slots", "grid", "uavs", "gts", "ris", "antenna",
                        "radio", "comm_radius_m"}
    assert doc["uavs"]["rotor"]["P0_w"] == pytest.approx(79.856, abs=1e-3)
    assert doc["uavs"]["rotor"]["P1_w"] == pytest.approx(88.628, abs=1e-3)
    assert len(doc["gts"]["positions_m"]) == 6


def test_non_paper_families_use_free_space_xi() -> None:
    for name in ("dense_gts", "sparse_wide", "deep_urban", "swarm"):
        sc = load_scenario(name)
        assert sc.radio.xi == pytest.approx((sc.radio.wavelength_m / (4 * math.pi)) ** 2)


def test_family_sizes() -> None:
    dense, wide, swarm = load_scenario("dense_gts"), load_scenario("sparse_wide"), load_scenario("swarm")
    assert dense.num_gts >= 30
    assert (wide.grid.nx - 1) * wide.grid.cell_m >= 3000 and wide.num_uavs <= 5
    assert swarm.num_uavs >= 30
    urban = load_scenario("deep_urban")
    assert (urban.radio.los_a, urban.radio.los_b) == (27.23, 0.08)


def test_clustered_gts_sit_near_few_sites() -> None:
    sc = load_scenario("dense_gts", 0)
    gts = np.asarray(sc.gts.positions_m)
    sites = load_family("dense_gts").spec.gts.sites
    # GT k belongs to site k mod sites: members of one site lie within 2 radii of each other
    for s in range(sites):
        members = gts[s::sites]
        assert np.linalg.norm(members - members.mean(axis=0), axis=1).max() <= 2 * 60.0


def test_deep_urban_ris_is_sized_so_it_competes() -> None:
    """64 x 64 elements make the RIS worth a large rate gain 300 m off a GT; 16 x 16 would not (cascade ~ M^2)."""
    urban = load_scenario("deep_urban", 0)
    big = link_budget(urban)
    small_ris = urban.model_copy(update={"ris": urban.ris.model_copy(update={"rows": 16, "cols": 16})})
    small = link_budget(small_ris)
    assert big.offset_cascaded_gain > 10 * big.offset_direct_gain
    assert big.offset_rate_bps > 1.5 * big.offset_rate_no_ris_bps
    assert small.offset_cascaded_gain < 0.2 * small.offset_direct_gain
    assert small.offset_rate_bps < 1.05 * small.offset_rate_no_ris_bps
    assert big.offset_cascaded_gain / small.offset_cascaded_gain == pytest.approx(256.0, rel=1e-6)
    # flying over the GT still beats serving through the RIS from 300 m
    assert big.overhead_rate_bps > big.offset_rate_bps


@pytest.mark.parametrize("name", ["dense_gts", "sparse_wide", "deep_urban", "swarm"])
@pytest.mark.parametrize("motion", ["random", "to_gts"])
def test_comm_graph_is_neither_empty_nor_complete(name: str, motion: str) -> None:
    for instance in range(3):
        deg = graph_degree(load_scenario(name, instance), motion)
        assert deg.empty_fraction < 0.5 and deg.complete_fraction < 0.5, (instance, deg)
        assert 0.5 <= deg.mean_degree < load_scenario(name, instance).num_uavs - 1
