"""The oracle as an expert of the grid environment: its plans on training instances (cached) and a tracking policy.

An oracle plan (``sagin-plan/1``) is not an action sequence of the policies' environment: the policies choose one of
``slot_choices`` durations, and their RIS mode is ``aligned`` (the environment co-phases each UAV toward its vote),
where the plan holds any duration and its own phases. ``TrackingExpert`` maps the plan onto the policies' action
heads, slot by slot and from wherever each UAV is (so it labels states off the plan's path too):

| head | the expert's choice |
| --- | --- |
| hor, ver | the M3 move one cell and one level toward the plan's position at the slot's end (``step_toward``) |
| ma | the plan's MA position (M8) |
| vote | the GT the plan's UAV votes for (M16) |
| slot | the head's duration nearest the plan's t[n] (M4 raises it to the kinematic least) |

``tracked_plan`` plays it in ``BatchedEnv``: the recorded plan the evaluator scores, so oracle against tracked oracle
is what the grid policy's action space costs. ``OraclePlans`` keeps the oracle's plans of training instances
(``sagin_bench/scenario/splits.py``) in ``ROOT/FAMILY/plans/INSTANCE.json``, each written atomically and never
recomputed when present.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from sagin_bench.env import BatchedEnv, EnvOptions
from sagin_bench.errors import InputError
from sagin_bench.physics.kinematics import step_toward
from sagin_bench.plan import Plan, check_plan_fits, load_plan, save_plan
from sagin_bench.scenario import Scenario, load_scenario
from sagin_bench.scenario.splits import TRAINING_FIRST
from sagin_bench.solver import Budget, load_solver

from .heads import ActionSpace, SampledAction


class TrackingExpert:
    """The policy heads' actions that follow one plan (``[5, J, B]`` indices: hor, ver, ma, vote, slot).

    Args:
        plan: the plan to follow (its scenario's N slots and J UAVs).
        space: the policies' action space (``slot_choices`` durations on [t_min, t_max]).
    """

    def __init__(self, plan: Plan, space: ActionSpace) -> None:
        self.cells = torch.as_tensor(plan.cells)                  # [N+1, J, 2]
        self.levels = torch.as_tensor(plan.levels)                # [N+1, J]
        self.ma = torch.as_tensor(plan.ma)                        # [N, J]
        self.votes = torch.as_tensor(plan.votes)                  # [N, J]
        durations = space.slot_durations_s()                      # [S]
        gap = (torch.as_tensor(plan.slot_s).unsqueeze(-1) - durations).abs()
        self.slot_choice = gap.argmin(dim=-1)                     # [N]
        self.space = space

    def indices(self, env: BatchedEnv) -> torch.Tensor:
        """``[5, J, B]`` int64 head indices at ``env``'s current slot n, from each copy's own UAV positions."""
        n, b, j = env.slot_index, env.num_envs, env.num_uavs
        dev = env.device
        target_cells = self.cells[n + 1].to(dev).expand(b, j, 2).reshape(b * j, 2)
        target_levels = self.levels[n + 1].to(dev).expand(b, j).reshape(b * j)
        hor, ver = step_toward(env.cells.reshape(b * j, 2), env.levels.reshape(b * j), target_cells, target_levels)
        per_uav = (hor.view(b, j).T, ver.view(b, j).T, self.ma[n].to(dev).unsqueeze(-1).expand(j, b),
                   self.votes[n].to(dev).unsqueeze(-1).expand(j, b),
                   self.slot_choice[n].to(dev).expand(j, b))
        return torch.stack(per_uav)

    def action(self, env: BatchedEnv, dtype: torch.dtype = torch.float32) -> SampledAction:
        """The expert's action at ``env``'s current slot, in the heads' coordinates (no continuous heads)."""
        if self.space.beta_dim or self.space.angle_dim:
            raise ValueError("the tracking expert has no RIS head: use the aligned RIS mode")
        idx = self.indices(env)
        empty = torch.zeros(*idx.shape[1:], 0, dtype=dtype, device=env.device)
        return SampledAction(idx, empty, empty)


def tracked_plan(scenario: Scenario, plan: Plan, space: ActionSpace, options: EnvOptions) -> Plan:
    """``plan`` followed by ``TrackingExpert`` in a one-copy ``BatchedEnv`` (``options`` must record): the recorded
    plan, for the evaluator."""
    env = BatchedEnv(scenario, 1, options)
    expert = TrackingExpert(plan, space)
    env.reset()
    while not env.done:
        env.step(expert.action(env, env.dtype).to_env(space))
    return env.recorded_plan(0)


@dataclass
class OraclePlans:
    """The oracle's plans of one family's training instances, cached on disk.

    Args (fields):
        root: the cache folder (``out/bc`` by default); plans go to ``root/FAMILY/plans/INSTANCE.json``.
        family: the scenario family.
        solver: the registered oracle (``sca_oracle``).
        budget: its budget (``smoke`` or ``quick``).
    """

    root: Path
    family: str
    solver: str = "sca_oracle"
    budget: Budget = "smoke"
    cpu_s: dict[int, float] = field(default_factory=dict)
    """CPU seconds of each plan computed by this object (cached ones are absent)."""

    def path(self, instance: int) -> Path:
        return self.root / self.family / "plans" / f"{instance}.json"

    def get(self, instance: int) -> tuple[Scenario, Plan]:
        """The instance and its oracle plan: read from the cache, or solved (through the registered solver) and
        stored. Only training instances (>= ``TRAINING_FIRST``) are accepted."""
        if instance < TRAINING_FIRST:
            raise InputError("agents.expert", "instance",
                             f"{instance} is not a training instance (>= {TRAINING_FIRST})")
        scenario = load_scenario(self.family, instance)
        path = self.path(instance)
        if path.exists():
            plan = load_plan(path)
            check_plan_fits(plan, scenario, str(path))
            return scenario, plan
        began = time.process_time()
        plan = load_solver(self.solver).solve(scenario, 0, self.budget).plan
        self.cpu_s[instance] = time.process_time() - began
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {**(plan.meta or {}), "family": self.family, "instance": instance, "budget": self.budget}
        save_plan(Plan(**{**plan.__dict__, "solver": self.solver, "meta": meta}), path)
        return scenario, plan

    def cached(self) -> list[int]:
        """The instances whose plans are on disk, in order."""
        folder = self.root / self.family / "plans"
        return sorted(int(p.stem) for p in folder.glob("*.json")) if folder.exists() else []
