"""Issue 35 item 3: budgets from curves. A policy is validated C2 first while it trains; the run keeps the best
validated policy, stops after ``--patience`` validations without a better one, exports that policy and a committed
log with one row per validation; a drawn copy and a greedy copy can share one environment."""

from __future__ import annotations

import dataclasses
import json
import math

import pandas as pd
import pytest
import torch

from agents.checkpoint import load, policy_from_record
from agents.heads import PolicyHeads
from agents.solver import QUICK
from agents.train import TrainConfig, Trainer
from agents.validation import COLUMNS, BestValidated, c2_first_key
from sagin_bench.errors import InputError

TINY = dataclasses.replace(QUICK, method="ia2c", scenario="paper", hidden=8, num_envs=4, threads=1, steps=4800,
                           validate_every=1, validation_instances=1, eval_every=1000)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _score(feasible: float, shortfall: float, energy: float) -> dict[str, float]:
    return {"val_greedy_c2_feasible_fraction": feasible, "val_greedy_mean_shortfall": shortfall,
            "val_greedy_uj_per_bit": energy, "val_stochastic_c2_feasible_fraction": 0.0,
            "val_stochastic_mean_shortfall": 1.0, "val_stochastic_uj_per_bit": math.inf}


def test_c2_first_key_ranks_feasibility_before_shortfall_before_energy() -> None:
    assert c2_first_key(_score(0.4, 0.1, 90.0)) < c2_first_key(_score(0.2, 0.0, 10.0))
    assert c2_first_key(_score(0.4, 0.01, 90.0)) < c2_first_key(_score(0.4, 0.02, 10.0))
    assert c2_first_key(_score(0.4, 0.01, 9.0)) < c2_first_key(_score(0.4, 0.01, 10.0))
    both = {**_score(0.0, 0.5, 10.0), "val_stochastic_c2_feasible_fraction": 0.6}
    assert c2_first_key(both)[0] == -0.6                   # the better way of playing counts


def test_best_validated_keeps_the_best_weights_and_counts_the_stale_validations() -> None:
    best = BestValidated({"w": torch.zeros(2)})
    assert best.offer(_score(0.2, 0.1, 5.0), {"w": torch.ones(2)}, episode=3)
    assert not best.offer(_score(0.2, 0.1, 6.0), {"w": torch.full((2,), 7.0)}, episode=4)
    assert not best.offer(_score(0.0, 0.0, 1.0), {"w": torch.full((2,), 8.0)}, episode=5)
    assert (best.episode, best.stale, best.weights["w"].tolist()) == (3, 2, [1.0, 1.0])


def test_a_mask_plays_greedy_copies_greedily_and_draws_the_others_as_an_all_drawn_call() -> None:
    torch.manual_seed(0)
    j, b, n = 3, 4, 5
    out = type("Out", (), {})()
    out.logits = [torch.randn(j, b, n) for _ in range(5)]
    out.concentration1 = out.concentration0 = torch.ones(j, b, 0)
    out.angle_mean, out.angle_log_std = torch.zeros(j, b, 0), torch.zeros(j, 1, 0)
    mask = torch.tensor([True, False, True, False])
    torch.manual_seed(1)
    mixed = PolicyHeads.sample(out, mask)
    torch.manual_seed(1)
    drawn = PolicyHeads.sample(out, False)
    greedy = PolicyHeads.sample(out, True)
    assert torch.equal(mixed.indices[:, :, mask], greedy.indices[:, :, mask])
    assert torch.equal(mixed.indices[:, :, ~mask], drawn.indices[:, :, ~mask])
    assert not torch.equal(drawn.indices, greedy.indices)


def test_patience_stops_the_run_and_the_export_is_the_best_validated_policy(tmp_path) -> None:
    cfg = dataclasses.replace(TINY, patience=1)
    trainer = Trainer(cfg, tmp_path / "run")
    trainer.train()
    assert trainer.stopped and trainer.env_steps < cfg.steps
    assert trainer.best.episode >= 1 and trainer.best.stale == 1
    trainer.export(tmp_path / "p.pt", "test")
    record = load(tmp_path / "p.pt")
    exported = policy_from_record(record, "p.pt")
    for name, value in exported.state_dict().items():      # float16 copy of the best weights, not the last ones
        assert torch.allclose(value.float(), trainer.best.weights[name].float(), atol=1e-2, rtol=1e-2)
    log = pd.read_csv(tmp_path / "p.log.csv")
    full = pd.read_csv(tmp_path / "run" / "log.csv")
    assert len(log) == full[COLUMNS[0]].notna().sum() == trainer.episodes
    assert log["best"].sum() == 1 and int(log.loc[log["best"] == 1, "episode"].iloc[0]) == trainer.best.episode
    assert {"explained_variance", "entropy_vote", "multiplier_mean", *COLUMNS} <= set(log.columns)
    provenance = json.loads((tmp_path / "p.json").read_text())
    assert provenance["stopped_early"] and provenance["validated_episode"] == trainer.best.episode
    again = Trainer.resume(tmp_path / "run")                # a stopped run resumes stopped, its best kept
    assert again.stopped and again.best.episode == trainer.best.episode
    steps = again.env_steps
    again.train()
    assert again.env_steps == steps


def test_patience_needs_validations() -> None:
    with pytest.raises(InputError, match="--patience"):
        TrainConfig(patience=2).check()
    with pytest.raises(InputError, match="--patience"):
        TrainConfig(patience=-1, validate_every=1).check()
