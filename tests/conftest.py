"""Shared fixtures: a tiny hand-checkable scenario document and plan builders; every test is seeded."""

from __future__ import annotations

import copy
import functools
import math
import random
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import settings

from sagin_bench.plan import Plan
from sagin_bench.scenario import Scenario, family_names, load_scenario, scenario_from_dict
from sagin_bench.solver import available_solvers, load_solver, registered_min_cells, registered_plays

PAPER_ROTOR = {"P0_w": 79.85628, "P1_w": 88.62793774108202, "P2_w_per_mps": 11.46, "U_tip_mps": 120.0,
               "v0_mps": 4.3, "d0": 0.6, "s": 0.05, "rho_kg_m3": 1.225, "G_m2": 0.503}


settings.register_profile("deterministic", derandomize=True, database=None)
settings.load_profile("deterministic")


def tiny_doc(**updates: Any) -> dict[str, Any]:
    """A sagin-scenario/1 document: J = 2 UAVs, K = 2 GTs, N = 3 slots, a 2 x 2 RIS, Q = 1, paper radio.

    ``updates`` replace top-level sections (dicts are merged one level deep).
    """
    doc: dict[str, Any] = {
        "format": "sagin-scenario/1", "family": "tiny", "instance": 0, "slots": 3,
        "grid": {"nx": 10, "ny": 10, "cell_m": 10.0, "level_m": 2.0, "level_min": 30, "level_max": 60},
        "uavs": {"count": 2, "start_cells": [[0, 0], [5, 5]], "start_levels": [50, 50],
                 "final_cells": None, "final_required": False, "vmax_h_mps": 10.0, "vmax_v_mps": 10.0,
                 "slot_min_s": 1.0, "slot_max_s": 3.0, "tx_power_w": 0.5, "rotor": dict(PAPER_ROTOR)},
        "gts": {"positions_m": [[0.0, 0.0], [50.0, 50.0]], "demand_bits": [1.0e6, 2.0e6]},
        "ris": {"position_m": [45.0, 45.0, 25.0], "rows": 2, "cols": 2, "row_spacing_m": 0.05,
                "col_spacing_m": 0.05, "amplitude": 1.0},
        "antenna": {"offsets_m": [[0.0, 0.0]]},
        "radio": {"bandwidth_hz": 2e6, "noise_psd_w_per_hz": 10 ** (-19.9), "wavelength_m": 0.1,
                  "xi": 10 ** 0.3, "los_a": 9.61, "los_b": 0.16},
        "comm_radius_m": 100.0,
    }
    for key, value in updates.items():
        if isinstance(value, dict) and isinstance(doc.get(key), dict):
            doc[key] = {**doc[key], **value}
        else:
            doc[key] = value
    return copy.deepcopy(doc)


def tiny_scenario(**updates: Any) -> Scenario:
    """``tiny_doc`` validated into a ``Scenario``."""
    return scenario_from_dict(tiny_doc(**updates), "tiny")


ORACLES_SKIP_FAMILIES = frozenset({"swarm"})
"""Families too large for the oracles in the suite (about a minute each even at the smoke budget); their
oracle plans are exercised by ``make results`` and ``benchmarks/oracle_speed.py``."""


FEW_CELLS_WITNESS = "paper"
"""The one family on which the every-solver tests also run the solvers that the runner's default selection leaves
out for want of M25 cells (``min_cells``: ``cell_oracle``, on one cell an ``sca_oracle`` solve of a cropped
instance, about 10 s a family); elsewhere they follow that selection."""


def solvers_to_check(family: str) -> list[str]:
    """The registered solvers the every-solver-on-every-family tests run on ``family``: those the runner's default
    selection runs on its instance 1 (``registered_plays``: a learned solver with a committed policy for the family;
    ``registered_min_cells``: enough cells, except on ``FEW_CELLS_WITNESS``)."""
    skip = {"sca_oracle", "nlp_oracle", "cell_oracle"} if family in ORACLES_SKIP_FAMILIES else set()
    cells = math.inf if family == FEW_CELLS_WITNESS else load_scenario(family, 1).num_cells
    return [name for name in available_solvers()
            if name not in skip and registered_plays(name, family) and registered_min_cells(name) <= cells]


def families_sharing_plans() -> list[Any]:
    """``family_names()`` as pytest parameters, each family in its own xdist group: with ``--dist loadgroup``
    (``make test``) the tests that read every solver's ``solved_plan`` on a family run in one worker, which solves
    them once instead of once per worker."""
    return [pytest.param(family, marks=pytest.mark.xdist_group(f"plans-{family}")) for family in family_names()]


@functools.cache
def solved_plan(family: str, instance: int, solver: str) -> Plan:
    """A registered solver's plan (seed 0, ``smoke`` budget), computed once per test session: the tests that
    check every solver on every family share it."""
    return load_solver(solver).solve(load_scenario(family, instance), 0, "smoke").plan


def hover_plan(sc: Scenario, slot_s: float = 2.0) -> Plan:
    """Every UAV hovers at its start; votes GT 0; zero phases; MA index 0."""
    n, j, m = sc.num_slots, sc.num_uavs, sc.num_ris_elements
    cells = np.repeat(np.asarray(sc.uavs.start_cells, dtype=np.int64)[None], n + 1, axis=0)
    levels = np.repeat(np.asarray(sc.uavs.start_levels, dtype=np.int64)[None], n + 1, axis=0)
    return Plan(cells=cells, levels=levels, slot_s=np.full(n, slot_s), ma=np.zeros((n, j), np.int64),
                votes=np.zeros((n, j), np.int64), phases=np.zeros((n, j, m)))


@pytest.fixture(autouse=True)
def _seed_everything() -> None:
    random.seed(0)
    np.random.seed(0)
    torch.manual_seed(0)


@pytest.fixture
def one_torch_thread():
    """Torch on one thread for the test (as every training worker runs), the previous count restored after."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
