"""The one judge: strict scoring of any sagin-plan/1 plan on a scenario (M18, M18b, M19, C1..C8, M20, cells M25-M27).

``evaluate`` never repairs a plan: it scores exactly the positions, durations, MA positions, votes
and phases it is given, through the same ``SystemModel`` the environment uses, and lists every
violated constraint. Any ``Plan`` it is given, loaded or built in memory, is validated first
(``check_plan``: NaN or infinity never reaches the physics). A metric that overflows float64 (an
absurd but finite duration or speed) is reported as undefined, never as a number, and such a plan is
never feasible. Three verdicts, each named for what it checks: ``c2_feasible`` (every GT's demand met, C2),
``other_constraints_met`` (no violation of C1, C3..C8 or the required final position, M20) and ``feasible``
(both: all of C1..C8). See docs/formats.md for the result format.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ..errors import PlanError, ScenarioError
from ..physics.antenna import antenna_positions_m
from ..physics.energy import propulsion_power_w, slot_energy_j
from ..physics.kinematics import speeds_mps
from ..physics.ris import Reflection
from ..physics.scheduling import delivered_bits
from ..plan import Plan, check_plan, check_plan_fits
from ..scenario import Scenario
from ..system import SystemModel
from .constraints import REL_TOL, Violation, check_constraints

__all__ = ["REL_TOL", "Evaluation", "Violation", "evaluate", "relative_shortfall"]


@dataclass(frozen=True)
class Evaluation:
    """The score of one plan. ``to_json_dict`` gives exactly the formats.md result."""

    energy_j: float
    energy_per_uav_j: list[float]
    bits_per_gt: list[float]
    energy_per_bit_j: float | None
    """M18; None when no bit was delivered (printed as null)."""
    energy_per_useful_bit_j: float | None
    """M18b; None when no useful bit was delivered."""
    c2_satisfied_fraction: float
    c2_shortfall_bits: float
    mission_time_s: float
    c2_feasible: bool
    """Every GT's demand met (C2: ``c2_satisfied_fraction == 1``)."""
    other_constraints_met: bool
    """No violation of C1, C3..C8 or the required final position, and every metric finite."""
    feasible: bool
    """All of C1..C8: ``c2_feasible and other_constraints_met``."""
    violations: list[Violation]
    slot_energy_j: np.ndarray
    """``[N, J]`` energy per UAV and slot (M7), J; not part of the JSON result."""
    served_gt: np.ndarray
    """``[N]`` scheduled GT per slot (M16); with C > 1 cells ``[N, C]``, -1 in a cell without voters (M26); not
    part of the JSON result."""
    served_rate_bps: np.ndarray
    """``[N]`` rate of the scheduled GT per slot (M15), bit/s; with cells ``[N, C]`` (M27); not part of the JSON
    result."""
    undefined: dict[str, str] = field(default_factory=dict)
    """Result keys (``energy_j``, ``bits_per_gt[3]``, ``violations[0].amount``) whose value is not a finite number,
    and why; the JSON result prints them as null and lists them under ``undefined``."""

    def to_json_dict(self) -> dict[str, Any]:
        """The evaluation result exactly as docs/formats.md specifies (non-finite numbers as null, explained under
        ``undefined``)."""
        return {**_nulled(self._raw_dict()), "undefined": dict(self.undefined)}

    def _raw_dict(self) -> dict[str, Any]:
        return {
            "energy_j": self.energy_j, "energy_per_uav_j": self.energy_per_uav_j,
            "bits_per_gt": self.bits_per_gt, "energy_per_bit_j": self.energy_per_bit_j,
            "energy_per_useful_bit_j": self.energy_per_useful_bit_j,
            "c2_satisfied_fraction": self.c2_satisfied_fraction, "c2_shortfall_bits": self.c2_shortfall_bits,
            "mission_time_s": self.mission_time_s, "c2_feasible": self.c2_feasible,
            "other_constraints_met": self.other_constraints_met, "feasible": self.feasible,
            "violations": [v.to_json_dict() for v in self.violations],
        }


def _nulled(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no infinity)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _nulled(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nulled(v) for v in value]
    return value


def _non_finite(doc: dict[str, Any], prefix: str = "") -> dict[str, str]:
    """Keys of the result document whose float is infinite or NaN, with the reason."""
    out: dict[str, str] = {}
    items = doc.items() if isinstance(doc, dict) else enumerate(doc)
    for key, value in items:
        name = f"{prefix}[{key}]" if isinstance(key, int) else (f"{prefix}.{key}" if prefix else key)
        if isinstance(value, float) and not math.isfinite(value):
            out[name] = ("infinite: the value overflows float64 (an extreme slot duration or speed)"
                         if math.isinf(value) else "not a number: an overflow met a zero or another overflow")
        elif isinstance(value, (dict, list)):
            out.update(_non_finite(value, name))
    return out


def _ratio(energy: float, bits: float) -> float | None:
    return energy / bits if bits > 0 else None


def _refuse_undefined_geometry(scenario: Scenario, model: SystemModel, plan: Plan, pos: torch.Tensor,
                               served: torch.Tensor, rate: torch.Tensor, source: str) -> None:
    """A plan that puts an antenna exactly on a served GT or on a RIS (possible only by breaking C5)
    leaves M10 / M11 undefined (distance 0): refuse it, naming the slot and the UAV."""
    i, c = (int(v) for v in torch.nonzero(~torch.isfinite(rate))[0])                    # rate, served: [N, C]
    antenna = antenna_positions_m(pos[i + 1], model.ma_offsets_m, torch.from_numpy(plan.ma[i]))   # [J, 3]
    for what, point in (("the scheduled GT", model.gt_m[served[i, c]]), ("the RIS reference element",
                                                                         model.cell_ris_m[c])):
        hit = torch.nonzero(torch.linalg.vector_norm(antenna - point, dim=-1) == 0)
        if hit.numel():
            j = int(hit[0])
            raise PlanError(source, f"cells[{i + 1}][{j}]", f"slot {i + 1}, UAV {j}: the antenna sits on {what} "
                            "(distance 0), where the channel model is undefined")
    raise ScenarioError(f"scenario {scenario.family} instance {scenario.instance}", "radio",
                        f"the rate of slot {i + 1} is not finite: the scenario's radio values (xi, tx_power_w, noise, "
                        "bandwidth) overflow M15")


def evaluate(scenario: Scenario, plan: Plan, source: str = "plan", model: SystemModel | None = None) -> Evaluation:
    """Score ``plan`` on ``scenario`` strictly (float64 on the CPU).

    Args:
        scenario: the instance the plan was made for.
        plan: the plan; a plan that cannot be scored raises ``PlanError`` naming ``source``.
        source: label of the plan in error messages (its file name).
        model: a prebuilt float64 ``SystemModel`` of ``scenario`` to reuse across many plans.

    Returns:
        The ``Evaluation``: energy (M7), bits (M17), M18, M18b, M19, mission time and violations.
    """
    plan = check_plan(plan, source)
    check_plan_fits(plan, scenario, source)
    model = model or SystemModel.build(scenario)
    k = scenario.num_gts
    cells, levels = torch.from_numpy(plan.cells), torch.from_numpy(plan.levels)
    t = torch.from_numpy(plan.slot_s)
    pos = model.positions_m(cells, levels)                                   # [N+1, J, 3]
    v_h, v_v = speeds_mps(pos[:-1], pos[1:], t[:, None])                     # M5  [N, J]
    power = propulsion_power_w(v_h, v_v, model.rotor)                        # M6
    energy = slot_energy_j(t[:, None], power)                                # M7  [N, J]
    schedule = model.schedule(torch.from_numpy(plan.votes))                 # M16, M26 [N, C]
    reflection = Reflection.from_phases(torch.from_numpy(plan.phases), schedule.weights)   # M12 (per cell, M27)
    rate = model.cell_rates_bps(pos[1:], torch.from_numpy(plan.ma), schedule, reflection)   # [N, C]
    served = schedule.served
    if not bool(torch.isfinite(rate).all()):
        _refuse_undefined_geometry(scenario, model, plan, pos, served, rate, source)
    bits = delivered_bits(t[:, None].expand_as(rate).flatten(), rate.flatten(), served.flatten(), k).numpy()  # M17
    if model.num_cells == 1:
        served, rate = served[:, 0], rate[:, 0]
    else:
        served = torch.where(schedule.members.any(dim=-1), served, -1)

    violations = check_constraints(scenario, plan, v_h.numpy(), v_v.numpy())
    demand = np.asarray(scenario.gts.demand_bits)
    total_energy = float(energy.sum())
    c2_satisfied = float((bits >= demand).mean())
    ev = Evaluation(
        energy_j=total_energy,
        energy_per_uav_j=energy.sum(dim=0).tolist(),
        bits_per_gt=bits.tolist(),
        energy_per_bit_j=_ratio(total_energy, float(bits.sum())),                    # M18
        energy_per_useful_bit_j=_ratio(total_energy, float(np.minimum(bits, demand).sum())),  # M18b
        c2_satisfied_fraction=c2_satisfied,                                          # M19
        c2_shortfall_bits=float(np.maximum(demand - bits, 0.0).sum()),
        mission_time_s=float(t.sum()),
        c2_feasible=c2_satisfied == 1.0,                                              # C2
        other_constraints_met=not violations,
        feasible=c2_satisfied == 1.0 and not violations,
        violations=violations,
        slot_energy_j=energy.numpy(),
        served_gt=served.numpy(),
        served_rate_bps=rate.numpy(),
    )
    undefined = _non_finite(ev._raw_dict())
    if not undefined:
        return ev
    # a non-finite score is never feasible
    return dataclasses.replace(ev, other_constraints_met=False, feasible=False, undefined=undefined)


def relative_shortfall(bits_per_gt: Sequence[float], demand_bits: Sequence[float]) -> float:
    """Mean over the K GTs of max(0, D_k - b_k) / D_k (C2's shortfall relative to each demand, dimensionless):
    0 when every demand is met, 1 when no bit is delivered; a GT with D_k = 0 contributes 0."""
    bits, demand = np.asarray(bits_per_gt, dtype=float), np.asarray(demand_bits, dtype=float)
    short = np.divide(np.maximum(demand - bits, 0.0), demand, out=np.zeros_like(demand), where=demand > 0)
    return float(short.mean()) if len(short) else 0.0
