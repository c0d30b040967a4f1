"""Seeded instance generation: a family plus an instance number give one resolved ``Scenario``.

Instance ``i`` of a family is drawn from ``SeedSequence([crc32(stream), i])``, where ``stream`` is the
root of the family's ``base`` chain, so an ablation (``no_ris``, ``fixed_antenna``) scores the very
same GT layouts and demands as the family it ablates. Draw order: GT positions, then demands.
"""

from __future__ import annotations

import math
import zlib
from typing import Any

import numpy as np

from ..units import dbm_to_w, free_space_xi
from .cells import split_into_cells
from .family import Family, FamilySpec
from .model import SCENARIO_FORMAT, Scenario, scenario_from_dict


def instance_rng(stream: str, instance: int) -> np.random.Generator:
    """The random generator of instance ``instance`` of the seed stream ``stream``."""
    return np.random.default_rng(np.random.SeedSequence([zlib.crc32(stream.encode()), instance]))


def _area_m(spec: FamilySpec) -> tuple[float, float]:
    return (spec.grid.nx - 1) * spec.grid.cell_m, (spec.grid.ny - 1) * spec.grid.cell_m


def draw_gt_positions_m(spec: FamilySpec, rng: np.random.Generator) -> np.ndarray:
    """GT positions ``[K, 2]`` metres: uniform over the area inside the margin, or clustered at incident sites.

    ``clustered``: site centres are uniform in ``site_box_m`` (default: the area inside the margin);
    GT k belongs to site k mod sites and lies uniformly in a disc of ``site_radius_m`` around it.
    """
    g = spec.gts
    width, height = _area_m(spec)
    lo = np.array([g.margin_m, g.margin_m])
    hi = np.array([width - g.margin_m, height - g.margin_m])
    if g.layout == "uniform":
        return rng.uniform(lo, hi, size=(g.count, 2))
    if g.site_box_m is not None:
        lo, hi = np.array(g.site_box_m[:2]), np.array(g.site_box_m[2:])
    sites = rng.uniform(lo, hi, size=(g.sites, 2))
    radius = g.site_radius_m * np.sqrt(rng.uniform(size=g.count))
    angle = rng.uniform(0.0, 2.0 * math.pi, size=g.count)
    offsets = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1)
    return sites[np.arange(g.count) % g.sites] + offsets


def draw_demands_bits(spec: FamilySpec, rng: np.random.Generator) -> np.ndarray:
    """Demands ``[K]`` bits, uniform in [low_bits, high_bits]."""
    d = spec.gts.demand
    return rng.uniform(d.low_bits, d.high_bits, size=spec.gts.count)


def start_formation(spec: FamilySpec) -> tuple[list[list[int]], list[int]]:
    """Start cells ``[J][2]`` and levels ``[J]``: a block ``columns`` wide, ``spacing_cells`` apart."""
    s = spec.uavs.start
    cells = [[s.cell[0] + s.spacing_cells * (j % s.columns), s.cell[1] + s.spacing_cells * (j // s.columns)]
             for j in range(spec.uavs.count)]
    return cells, [s.level] * spec.uavs.count


def make_instance(family: Family, instance: int) -> Scenario:
    """Resolve instance ``instance`` of ``family`` into a validated sagin-scenario/1 ``Scenario``: with the family's
    ``cells`` (M25), its GTs split into equal cells by position (``cells.split_into_cells``, balanced)."""
    from ..physics.antenna import ma_offsets_grid_m  # here: reading a family's files needs no torch

    spec = family.spec
    rng = instance_rng(family.stream, instance)
    gts = draw_gt_positions_m(spec, rng)
    demands = draw_demands_bits(spec, rng)
    cells, levels = start_formation(spec)
    u, r, lam = spec.uavs, spec.radio, spec.radio.wavelength_m
    doc: dict[str, Any] = {
        "format": SCENARIO_FORMAT,
        "family": spec.name,
        "instance": instance,
        "slots": spec.slots,
        "grid": spec.grid.model_dump(),
        "uavs": {
            "count": u.count, "start_cells": cells, "start_levels": levels,
            "final_cells": None if u.final_cell is None else [list(u.final_cell)] * u.count,
            "final_required": u.final_required,
            "vmax_h_mps": u.vmax_h_mps, "vmax_v_mps": u.vmax_v_mps,
            "slot_min_s": u.slot_min_s, "slot_max_s": u.slot_max_s, "tx_power_w": u.tx_power_w,
            "rotor": u.rotor.model_dump(),
        },
        "gts": {"positions_m": gts.tolist(), "demand_bits": demands.tolist()},
        "ris": {
            "position_m": list(spec.ris.position_m), "rows": spec.ris.rows, "cols": spec.ris.cols,
            "row_spacing_m": spec.ris.spacing_wavelengths * lam,
            "col_spacing_m": spec.ris.spacing_wavelengths * lam,
            "amplitude": spec.ris.amplitude,
        },
        "antenna": {"offsets_m": ma_offsets_grid_m(spec.antenna.points_per_side,
                                                   spec.antenna.spacing_wavelengths * lam).tolist()},
        "radio": {
            "bandwidth_hz": r.bandwidth_hz, "noise_psd_w_per_hz": dbm_to_w(r.noise_psd_dbm_per_hz),
            "wavelength_m": lam, "xi": free_space_xi(lam) if r.xi == "free_space" else r.xi,
            "los_a": r.los_a, "los_b": r.los_b,
        },
        "comm_radius_m": spec.comm_radius_m,
    }
    scenario = scenario_from_dict(doc, f"{family.source} (instance {instance})", job_size_cap=spec.job_size_cap)
    if spec.cells is None:
        return scenario
    return split_into_cells(scenario, spec.cells.count, balanced=True, job_size_cap=spec.job_size_cap)
