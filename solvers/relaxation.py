"""The model-based family's continuous relaxation of the discrete model, scored with the shared physics.

A ``ContinuousPlan`` keeps the discrete model's physics but relaxes its decisions (docs/oracle.md):
positions anywhere in the box instead of cell centres, moves anywhere in the one-cell L1 diamond and
one level instead of the five grid moves, and TDMA relaxed to time shares of each slot per GT. The RIS
is co-phased toward the GT being served (the fleet's common recommendation, ``fleet_common_slopes``) and
each UAV's MA position is the best of the Q for that GT (``best_ma``), so neither is a variable.

``link_state`` and ``relaxed_score`` evaluate such a plan with the same physics modules the evaluator
uses (M6, M7, M9..M15); the solvers' surrogates (SCA bounds, the NLP) are tested against them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sagin_bench.physics.energy import propulsion_power_w
from sagin_bench.physics.link import gt_gain, rate_bps
from sagin_bench.physics.ris import Reflection
from sagin_bench.physics.scheduling import scheduled_gt
from sagin_bench.plan import Plan
from sagin_bench.system import SystemModel

from .shared import best_ma, fleet_common_slopes


@dataclass(frozen=True)
class ContinuousPlan:
    """A point of the relaxation (N slots, J UAVs, K GTs)."""

    positions_m: np.ndarray
    """``[N+1, J, 3]`` UAV centres; row 0 is the start, row n the end of slot n."""
    slot_s: np.ndarray
    """``[N]`` fleet slot durations t[n], seconds."""
    shares_s: np.ndarray
    """``[K, N]`` time of slot n given to GT k, seconds; non-negative, summing to at most t[n]."""


def continuous_from_plan(model: SystemModel, plan: Plan) -> ContinuousPlan:
    """The relaxation's image of a discrete plan: cell centres, its slot durations, the whole slot to
    the scheduled GT (M16)."""
    cells = torch.as_tensor(plan.cells)
    levels = torch.as_tensor(plan.levels)
    positions = model.positions_m(cells, levels).cpu().numpy().astype(np.float64)
    served = scheduled_gt(torch.as_tensor(plan.votes), model.scenario.num_gts).numpy()
    n = plan.num_slots
    shares = np.zeros((model.scenario.num_gts, n))
    shares[served, np.arange(n)] = plan.slot_s
    return ContinuousPlan(positions, np.asarray(plan.slot_s, dtype=np.float64), shares)


@dataclass(frozen=True)
class LinkState:
    """Every UAV's link to every GT at the end of every slot, with the RIS co-phased toward that GT.

    All fields are ``[N, K, J]`` unless stated.
    """

    ma: np.ndarray
    """The best MA index for that GT."""
    antenna_m: np.ndarray
    """``[N, K, J, 3]`` antenna positions (M8)."""
    p_los: np.ndarray
    """LoS probability (M9)."""
    distance_m: np.ndarray
    """Antenna to GT distance, metres."""
    ris_distance_m: np.ndarray
    """Antenna to RIS reference element distance, metres."""
    cascaded_power: np.ndarray
    """|h_jk|^2 (M13) under the fleet's common profile."""
    rates_bps: np.ndarray
    """``[N, K]`` the rate GT k would get if scheduled (M14, M15)."""


def link_state(model: SystemModel, centres_m: np.ndarray) -> LinkState:
    """M8..M15 for every (slot, GT, UAV), vectorised.

    Args:
        model: the instance (float64).
        centres_m: ``[N, J, 3]`` UAV centres at the end of each slot.
    """
    sc = model.scenario
    k = sc.num_gts
    n, j, _ = centres_m.shape
    centres = torch.as_tensor(centres_m, dtype=model.dtype).unsqueeze(1).expand(n, k, j, 3)
    served = torch.arange(k).expand(n, k)
    ma = best_ma(model, centres, served)
    fleet = model.uav_links(centres, ma)
    reflection = Reflection.from_slopes(fleet_common_slopes(model, fleet, served))
    link = model.served_link(fleet, reflection, served)
    power = link.cascaded.abs().square()
    gain = gt_gain(link.p_los, link.distance_m, link.cascaded, sc.radio.xi)                 # M14
    rates = rate_bps(gain, sc.uavs.tx_power_w, sc.radio.bandwidth_hz, sc.radio.noise_psd_w_per_hz)  # M15
    ris_distance = (fleet.antenna_m - torch.as_tensor(model.ris.position_m, dtype=model.dtype)).norm(dim=-1)
    return LinkState(ma.numpy(), fleet.antenna_m.numpy(), link.p_los.numpy(), link.distance_m.numpy(),
                     ris_distance.numpy(), power.numpy(), rates.numpy())


def slot_energy_j(model: SystemModel, positions_m: np.ndarray, slot_s: np.ndarray) -> np.ndarray:
    """M5..M7 on continuous moves: ``[N, J]`` joules spent by each UAV in each slot."""
    move = np.diff(positions_m, axis=0)                                                # [N, J, 3]
    t = slot_s[:, None]
    v_h = torch.as_tensor(np.linalg.norm(move[..., :2], axis=-1) / t)
    v_v = torch.as_tensor(np.abs(move[..., 2]) / t)
    return t * propulsion_power_w(v_h, v_v, model.rotor).numpy()


@dataclass(frozen=True)
class RelaxedScore:
    """The relaxation's objective at a ``ContinuousPlan`` (not an evaluator score: never report it as one)."""

    energy_j: float
    """Total propulsion energy (M7 on continuous moves), joules."""
    bits: np.ndarray
    """``[K]`` bits per GT, sum_n share[k, n] r_k[n] (M17 with time shares)."""
    demand_bits: np.ndarray
    """``[K]`` demands D_k."""

    @property
    def shortfall_bits(self) -> np.ndarray:
        """``[K]`` max(0, D_k - b_k) (M19)."""
        return np.maximum(self.demand_bits - self.bits, 0.0)

    @property
    def energy_per_bit_j(self) -> float:
        """M18, J/bit (inf when no bit is delivered)."""
        total = float(self.bits.sum())
        return self.energy_j / total if total > 0 else float("inf")

    @property
    def energy_per_useful_bit_j(self) -> float:
        """M18b, J/bit."""
        useful = float(np.minimum(self.bits, self.demand_bits).sum())
        return self.energy_j / useful if useful > 0 else float("inf")


def relaxed_score(model: SystemModel, plan: ContinuousPlan, links: LinkState | None = None) -> RelaxedScore:
    """Energy, bits and demands of a continuous plan under the exact physics (``links`` is computed if absent)."""
    links = links if links is not None else link_state(model, plan.positions_m[1:])
    energy = float(slot_energy_j(model, plan.positions_m, plan.slot_s).sum())
    bits = (plan.shares_s * links.rates_bps.T).sum(axis=1)
    demands = np.asarray(model.scenario.gts.demand_bits, dtype=np.float64)
    return RelaxedScore(energy, bits, demands)


def strongest_pairs(rates: np.ndarray, gts_per_slot: int | None, slots_per_gt: int | None) -> np.ndarray:
    """``[K, N]`` which (GT, slot) pairs a restricted schedule may use: in every slot the ``gts_per_slot`` GTs
    of the largest rate, and for every GT its ``slots_per_gt`` slots of the largest rate (``rates`` ``[K, N]``,
    any unit; ties by index). None keeps every pair."""
    k, n = rates.shape
    if gts_per_slot is None or slots_per_gt is None:
        return np.ones((k, n), dtype=bool)
    keep = np.zeros((k, n), dtype=bool)
    top_gts = np.argsort(-rates, axis=0, kind="stable")[:gts_per_slot]                # [C, N]
    keep[top_gts, np.arange(n)[None]] = True
    top_slots = np.argsort(-rates, axis=1, kind="stable")[:, :slots_per_gt]            # [K, S]
    keep[np.arange(k)[:, None], top_slots] = True
    return keep
