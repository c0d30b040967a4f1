"""A policy's validation score, C2 first: played greedily and drawn from it on validation instances, each episode
scored by the evaluator (the one judge).

Per way of playing (``greedy``, ``stochastic``) three numbers, the order in which the leaderboard ranks:

- ``c2_feasible_fraction``: share of episodes in which every GT received its demand (C2, no tolerance);
- ``mean_shortfall``: mean over episodes and GTs of max(0, 1 - b_k / D_k), a fraction of each GT's demand;
- ``uj_per_bit``: mean energy per delivered bit (µJ/bit) over the episodes that delivered bits (inf if none did).

``c2_first_key`` ranks two scores; the trainer keeps the policy of the best one (``TrainConfig.patience``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import torch

from sagin_bench.env import BatchedEnv, EnvOptions
from sagin_bench.evaluate import Evaluation, evaluate
from sagin_bench.plan import Plan
from sagin_bench.scenario import Scenario, load_scenario

from .methods import Method
from .rollout import play_copies

WAYS = ("greedy", "stochastic")
MEASURES = ("c2_feasible_fraction", "mean_shortfall", "uj_per_bit")
COLUMNS = tuple(f"val_{way}_{m}" for way in WAYS for m in MEASURES)
"""The training log's validation columns."""


def relative_shortfall(scenario: Scenario, ev: Evaluation) -> float:
    """mean_k max(0, 1 - b_k / D_k) over the GTs with a demand (0 if none has one)."""
    demand = np.asarray(scenario.gts.demand_bits, dtype=np.float64)
    bits = np.asarray(ev.bits_per_gt, dtype=np.float64)
    has = demand > 0
    return float(np.mean(np.clip(1.0 - bits[has] / demand[has], 0.0, 1.0))) if has.any() else 0.0


Play = Callable[[Scenario, torch.Tensor], list[Plan]]
"""Plays one episode per way on an instance: ``(scenario, greedy [len(WAYS)] bool)`` -> a plan per way, greedy
where the mask says so, else drawn with torch's global generator."""


def validation_score(policy: Method | None, family: str, instances: Sequence[int], options: EnvOptions | None,
                     seed: int = 0, play: Play | None = None) -> dict[str, float]:
    """``COLUMNS`` of ``policy`` on ``family``'s ``instances``: one greedy and one drawn episode each, played as two
    copies of one environment (the drawn one with torch seeded ``seed + i`` for the i-th instance; the caller's
    generator state is kept).

    ``options`` must record (``record=True``): the plans are the environment's recorded episodes. ``play`` replaces
    the in-house ``play_copies`` (a TorchRL actor's episodes; ``policy`` and ``options`` are then unused)."""
    scores: dict[str, list[tuple[bool, float, float | None]]] = {w: [] for w in WAYS}
    greedy_mask = torch.tensor([way == "greedy" for way in WAYS])
    with torch.random.fork_rng():
        for i, instance in enumerate(instances):
            sc = load_scenario(family, instance)
            torch.manual_seed(seed + i)
            plans = (play(sc, greedy_mask) if play is not None
                     else play_copies(policy, BatchedEnv(sc, len(WAYS), options), greedy_mask)[0])
            for way, plan in zip(WAYS, plans, strict=True):
                ev = evaluate(sc, plan)
                scores[way].append((ev.c2_satisfied_fraction == 1.0, relative_shortfall(sc, ev),
                                    ev.energy_per_bit_j))
    out: dict[str, float] = {}
    for way, rows in scores.items():
        energies = [e for _, _, e in rows if e is not None]
        out[f"val_{way}_c2_feasible_fraction"] = float(np.mean([f for f, _, _ in rows]))
        out[f"val_{way}_mean_shortfall"] = float(np.mean([s for _, s, _ in rows]))
        out[f"val_{way}_uj_per_bit"] = float(np.mean(energies)) * 1e6 if energies else math.inf
    return out


def c2_first_key(score: dict[str, float]) -> tuple[float, float, float]:
    """The C2-first rank of a ``validation_score`` (smaller is better), the better of its two ways of playing:
    the larger C2-feasible share, then the smaller mean shortfall, then the smaller µJ/bit (the leaderboard's
    order)."""
    return min((-score[f"val_{way}_c2_feasible_fraction"], score[f"val_{way}_mean_shortfall"],
                score[f"val_{way}_uj_per_bit"]) for way in WAYS)


class BestValidated:
    """The best validated policy of a run so far (``c2_first_key``) and how many validations have passed since.

    Args:
        weights: the policy's state at the start (kept until a validation beats nothing, i.e. the first one).
    """

    def __init__(self, weights: dict[str, torch.Tensor]) -> None:
        self.weights = {k: v.detach().clone() for k, v in weights.items()}
        self.key = torch.full((3,), math.inf, dtype=torch.float64)
        """``[3]`` the best ``c2_first_key`` (inf before the first validation)."""
        self.episode = 0
        """The episode whose validation is the best (0: none yet)."""
        self.stale = 0
        """Validations since the best one."""

    def offer(self, score: dict[str, float], weights: dict[str, torch.Tensor], episode: int) -> bool:
        """Keep ``weights`` if ``score`` ranks better than the best so far; returns whether it did."""
        key = torch.tensor(c2_first_key(score), dtype=torch.float64)
        if tuple(key.tolist()) < tuple(self.key.tolist()):
            self.weights = {k: v.detach().clone() for k, v in weights.items()}
            self.key, self.episode, self.stale = key, episode, 0
            return True
        self.stale += 1
        return False

    def state(self) -> dict[str, object]:
        return {"weights": self.weights, "key": self.key, "episode": self.episode, "stale": self.stale}

    def restore(self, state: dict[str, object]) -> None:
        self.weights = dict(state["weights"])  # type: ignore[arg-type]
        self.key = state["key"].clone()  # type: ignore[union-attr]
        self.episode, self.stale = int(state["episode"]), int(state["stale"])  # type: ignore[arg-type]
