"""A policy's validation score, C2 first: played greedily and drawn from it on validation instances, each episode
scored by the evaluator (the one judge).

Per way of playing (``greedy``, ``stochastic``) three numbers, the order in which the leaderboard ranks:

- ``c2_feasible_fraction``: share of episodes in which every GT received its demand (C2, no tolerance);
- ``mean_shortfall``: mean over episodes and GTs of max(0, 1 - b_k / D_k), a fraction of each GT's demand;
- ``uj_per_bit``: mean energy per delivered bit (µJ/bit) over the episodes that delivered bits (inf if none did).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from sagin_bench.env import BatchedEnv, EnvOptions
from sagin_bench.evaluate import Evaluation, evaluate
from sagin_bench.scenario import Scenario, load_scenario

from .methods import Method
from .rollout import play_episode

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


def validation_score(policy: Method, family: str, instances: Sequence[int], options: EnvOptions,
                     seed: int = 0) -> dict[str, float]:
    """``COLUMNS`` of ``policy`` on ``family``'s ``instances`` (one greedy and one drawn episode each, the drawn one
    with torch seeded ``seed + i`` for the i-th instance; the caller's generator state is kept).

    ``options`` must record (``record=True``): the plans are the environment's recorded episodes."""
    scores: dict[str, list[tuple[bool, float, float | None]]] = {w: [] for w in WAYS}
    with torch.random.fork_rng():
        for i, instance in enumerate(instances):
            sc = load_scenario(family, instance)
            env = BatchedEnv(sc, 1, options)
            for way in WAYS:
                torch.manual_seed(seed + i)
                plan, _ = play_episode(policy, env, greedy=way == "greedy")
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
