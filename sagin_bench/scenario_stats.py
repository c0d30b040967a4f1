"""Physics-derived figures of a scenario: link budget, demand reasoning, communication-graph degree.

These are the numbers docs/scenarios.md quotes to justify each family's parameters (RIS size,
demands, R_comm). They come from the shared physics through ``SystemModel``, so they are the
figures the evaluator itself would produce for the same geometry. It sits above ``sagin_bench.scenario``
(it builds on the system model and the communication graph, which build on scenarios);
``python -m sagin_bench.scenario stats`` prints it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch

from .env.graph import adjacency
from .physics.kinematics import apply_moves, nearest_cells, step_toward
from .physics.link import direct_gain, rate_bps
from .physics.ris import Reflection, aligned_slopes_rad
from .scenario import Scenario
from .system import SystemModel


@dataclass(frozen=True)
class LinkBudget:
    """Rates (bit/s) and gains of one UAV serving one GT, medians over the instance's GTs."""

    overhead_rate_bps: float
    """One UAV directly above the GT at the lowest level, RIS aligned to it."""
    overhead_direct_gain: float
    """Direct-link gain (M10) of that UAV."""
    overhead_cascaded_gain: float
    """Blockage-weighted cascaded gain p |h|^2 (M13, M14) of that UAV, aligned phases."""
    offset_rate_bps: float
    """The UAV 300 m (horizontally) from the GT toward the RIS side, lowest level, RIS aligned."""
    offset_direct_gain: float
    offset_cascaded_gain: float
    offset_rate_no_ris_bps: float
    """As ``offset_rate_bps`` with the RIS contribution removed."""


@dataclass(frozen=True)
class DemandReasoning:
    """The physics-based demand scale: expected rate x mission time / K."""

    mission_time_s: float
    """N times the mid slot duration (t_min + t_max) / 2."""
    fleet_bits_at_overhead_rate: float
    """mission_time_s x overhead_rate_bps: what TDMA could deliver in one cell if every slot ran at that rate."""
    per_gt_share_bits: float
    """fleet_bits_at_overhead_rate x C / K: each of the C cells' sub-bands (M25, M26) serves its own GTs."""
    mean_demand_bits: float
    demand_to_share: float
    """mean D_k / per-GT share: above ~0.5 the demand binds for any policy that must travel."""


@dataclass(frozen=True)
class GraphDegree:
    """Degree statistics of the M21 graph along a reference motion, over all slots."""

    motion: str
    mean_degree: float
    empty_fraction: float
    """Fraction of slots with no edge at all."""
    complete_fraction: float
    """Fraction of slots where every pair is connected."""


def _single_uav(model: SystemModel, uav_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One UAV (centre MA, phases aligned to the GT) at ``uav_m [K, 3]`` serving GT k, for each k.

    Returns ``[K]`` tensors: its direct gain (M10), its blockage-weighted cascaded gain p |h|^2
    (M13, M14) and the GT's rate (M15).
    """
    sc = model.scenario
    radio = sc.radio
    k = sc.num_gts
    centre_q = int(torch.linalg.vector_norm(model.ma_offsets_m, dim=-1).argmin())
    fleet = model.uav_links(uav_m.unsqueeze(1), torch.full((k, 1), centre_q))            # J = 1
    reflection = Reflection.from_slopes(aligned_slopes_rad(fleet.g_ur, model.g_rg.select(torch.arange(k)[:, None])))
    args = (fleet, reflection, torch.arange(k))
    link = model.served_link(*args)
    direct = direct_gain(link.p_los, link.distance_m, radio.xi)[:, 0]
    cascaded = ((1.0 - link.p_los) * link.cascaded.abs().square())[:, 0]
    return direct, cascaded, model.served_rate_bps(*args)


def _rate_bps(scenario: Scenario, gain: torch.Tensor) -> torch.Tensor:
    return rate_bps(gain, scenario.uavs.tx_power_w, scenario.radio.bandwidth_hz, scenario.radio.noise_psd_w_per_hz)


def link_budget(scenario: Scenario) -> LinkBudget:
    """Median single-UAV figures over the instance's GTs (see ``LinkBudget``)."""
    model = SystemModel.build(scenario)
    height = scenario.grid.level_min * scenario.grid.level_m
    gts = model.gt_m
    overhead = gts + torch.tensor([0.0, 0.0, height], dtype=gts.dtype)
    ris_xy = torch.tensor(scenario.ris.position_m[:2], dtype=gts.dtype)
    toward = ris_xy - gts[:, :2]
    unit = toward / torch.linalg.vector_norm(toward, dim=-1, keepdim=True).clamp_min(1e-9)
    offset = torch.cat([gts[:, :2] + 300.0 * unit, torch.full_like(gts[:, :1], height)], dim=-1)
    d0, c0, r0 = _single_uav(model, overhead)
    d1, c1, r1 = _single_uav(model, offset)
    r2 = _rate_bps(scenario, d1)

    def med(x: torch.Tensor) -> float:
        return float(x.median())

    return LinkBudget(med(r0), med(d0), med(c0), med(r1), med(d1), med(c1), med(r2))


def demand_reasoning(scenario: Scenario, budget: LinkBudget) -> DemandReasoning:
    """Compare the instance's demands with expected rate x mission time x C / K (C cells, M25)."""
    u = scenario.uavs
    mission = scenario.num_slots * 0.5 * (u.slot_min_s + u.slot_max_s)
    fleet = mission * budget.overhead_rate_bps
    share = fleet * scenario.num_cells / scenario.num_gts
    mean_d = sum(scenario.gts.demand_bits) / scenario.num_gts
    return DemandReasoning(mission, fleet, share, mean_d, mean_d / share)


def _reference_paths(scenario: Scenario, motion: str, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Cells ``[N+1, J, 2]`` and levels ``[N+1, J]`` of a reference motion.

    ``random``: uniformly random M3 actions. ``to_gts``: UAV j heads for GT j mod K one cell per slot
    (the axis with the larger remaining gap first) and stays there.
    """
    g = scenario.grid
    gen = torch.Generator().manual_seed(seed)
    cells = torch.tensor(scenario.uavs.start_cells)
    levels = torch.tensor(scenario.uavs.start_levels)
    j = scenario.num_uavs
    gts = torch.tensor(scenario.gts.positions_m, dtype=torch.float64)
    target = nearest_cells(gts[torch.arange(j) % scenario.num_gts], g.nx, g.ny, g.cell_m)
    all_cells, all_levels = [cells], [levels]
    for _ in range(scenario.num_slots):
        if motion == "random":
            hor = torch.randint(0, 5, (j,), generator=gen)
            ver = torch.randint(0, 3, (j,), generator=gen)
        else:
            hor, ver = step_toward(cells, levels, target, levels)
        cells, levels = apply_moves(cells, levels, hor, ver, g.nx, g.ny, g.level_min, g.level_max)
        all_cells.append(cells)
        all_levels.append(levels)
    return torch.stack(all_cells), torch.stack(all_levels)


def graph_degree(scenario: Scenario, motion: str, seed: int = 0) -> GraphDegree:
    """Degree statistics of M21 (positions at the start of each slot) along a reference motion."""
    model = SystemModel.build(scenario)
    cells, levels = _reference_paths(scenario, motion, seed)
    adj = adjacency(model.positions_m(cells[:-1], levels[:-1]), scenario.comm_radius_m)   # [N, J, J]
    j = scenario.num_uavs
    edges = adj.sum(dim=(-1, -2))
    return GraphDegree(
        motion=motion,
        mean_degree=float(adj.sum(dim=-1).double().mean()),
        empty_fraction=float((edges == 0).double().mean()),
        complete_fraction=float((edges == j * (j - 1)).double().mean()) if j > 1 else 1.0,
    )


def scenario_stats(scenario: Scenario) -> dict[str, object]:
    """All figures of one instance, as a JSON-ready dict."""
    budget = link_budget(scenario)
    return {
        "family": scenario.family, "instance": scenario.instance,
        "link_budget": asdict(budget),
        "demand": asdict(demand_reasoning(scenario, budget)),
        "graph": [asdict(graph_degree(scenario, m)) for m in ("random", "to_gts")],
        "ris_elements": scenario.num_ris_elements,
        "xi": scenario.radio.xi,
        "snr_overhead_db": 10 * math.log10(2 ** (budget.overhead_rate_bps / scenario.radio.bandwidth_hz) - 1),
    }
