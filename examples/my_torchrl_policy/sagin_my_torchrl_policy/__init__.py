"""``my_torchrl_policy``: a TorchRL policy package for sagin_bench, the template for a user's own trained actor.

The actor is TorchRL's ``MultiAgentMLP`` (parameters shared by the UAVs) from each UAV's observation
``("agents", "observation")`` ``[J, D]`` to its ``box`` action ``[J, 5]`` (moves, MA, vote and slot duration as
[0, 1] entries the environment bins), squashed by a sigmoid into the action's bounds. ``agents.adapter.ActorSolver``
plays it in ``SaginTorchRLEnv`` on the benchmark's instance and returns the recorded plan; the runner scores it with
the evaluator like every other solver.

``WEIGHTS`` names a ``state_dict`` file (``torch.save(actor.state_dict(), path)`` after your training); without one
the network keeps its seeded initialisation, an untrained baseline that shows the plumbing, not a contender.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from agents.adapter import ActorSolver
from sagin_bench.scenario import Scenario

WEIGHTS: Path | None = None
"""Your trained ``state_dict`` (``None``: the seeded initialisation)."""
INIT_SEED = 0
"""Torch seed of the initial weights, so every run plays the same network."""


class _IntoBounds(nn.Module):
    """``low + (high - low) · sigmoid(x)``: any real output as an action inside the box (``[J, A]``)."""

    def __init__(self, low: torch.Tensor, high: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("low", low)
        self.register_buffer("high", high)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.low + (self.high - self.low) * torch.sigmoid(x)


def build_actor(env: Any) -> Any:
    """The ``TensorDictModule`` for ``env`` (a ``SaginTorchRLEnv`` in the ``box`` format): observation ``[J, D]`` ->
    ``("agents", "action")`` ``[J, A]``, with ``WEIGHTS`` loaded when set."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MultiAgentMLP

    from sagin_bench.env.torchrl_env import GROUP

    spec = env.full_action_spec[GROUP, "action"]
    obs_dim = env.full_observation_spec[GROUP, "observation"].shape[-1]
    torch.manual_seed(INIT_SEED)
    net = nn.Sequential(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=spec.shape[-1], n_agents=env.num_uavs,
                      centralised=False, share_params=True, depth=2, num_cells=32),
        _IntoBounds(spec.space.low[0], spec.space.high[0]))
    if WEIGHTS is not None:
        net.load_state_dict(torch.load(WEIGHTS, map_location="cpu", weights_only=True))
    return TensorDictModule(net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "action")])


class MyTorchRLPolicy(ActorSolver):
    """The example actor as a solver: deterministic (its network draws nothing), so one seed is enough."""

    name = "my_torchrl_policy"
    family = "marl"
    seeded = False
    greedy = True
    policy_source = "library"

    def actor(self, scenario: Scenario, env: Any) -> Any:
        return build_actor(env)

    def describe(self, scenario: Scenario) -> str:
        return f"example TorchRL MLP ({WEIGHTS or f'untrained, torch seed {INIT_SEED}'})"
