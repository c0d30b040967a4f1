"""``python -m agents.train``: A2C training of one of the six methods on one scenario instance.

    python -m agents.train --method neurcomm --scenario paper --alpha 0.9 --seed 0 --steps 1000000 --out DIR
        [--num-envs 64] [--ris-mode full|gradient|aligned] [--observation local|extended] [--device cuda]
        [--resume] [--export FILE.pt] [--init-policy FILE.pt] ...   (every field of ``TrainConfig`` is a flag)

B copies of the instance run in lockstep (``BatchedEnv``); each update plays a rollout of ``--rollout`` slots
(shorter than an episode, bootstrapped) and takes one A2C step (``a2c.py``) on the M24 returns (GAE with
``--gae-lambda`` < 1) of the M22 rewards shaped by the C2 multipliers (``lagrangian.py``; ``--constraint none``
trains on M22 alone). ``--train-instances fresh`` plays instance ``FRESH_INSTANCE_BASE + e`` in episode e (a
family policy, never the scored instances 0-4); ``--instance`` is then only the greedy evaluation's instance.
``--mix A,B,C`` (size-free policies) trains one policy on several families in turn: episode e plays member
e mod M's instance ``FRESH_INSTANCE_BASE + e``; the greedy evaluation and the validation average over the members.
``--steps`` counts env-steps (slots x copies).

The run folder holds ``checkpoint.pt`` (written atomically at rollout boundaries, every
``--checkpoint-every`` updates and at the end; ``--resume`` continues from it bit for bit on the same
device and thread count), ``config.json``, ``log.csv`` (one row per episode: its mean training reward (M22);
from its update the mean M23 reward, the mean neighbour count |N_j|, TD error, advantage-estimation error and
entropy; and the greedy policy's energy per bit and C2 from ``sagin_bench.evaluate``) and, when the optional
``tensorboard`` package is installed, ``tb/``.
A NaN or infinite loss stops the run with one line on stderr (exit 1); the last checkpoint is kept.
``--out`` and ``--export`` are checked before training (a folder and a ``.pt`` file that can be written); neither
may be under the committed ``agents/checkpoints/`` without ``--write-committed`` (``make retrain`` passes it).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import io
import json
import math
import random
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from sagin_bench.env import BatchedEnv, EnvOptions
from sagin_bench.env.core import OBSERVATION_MODES, REWARD_MODES, RIS_MODES
from sagin_bench.env.limits import check_device
from sagin_bench.errors import ArgumentParser, InputError, cli_entry, cli_int
from sagin_bench.evaluate import evaluate
from sagin_bench.run import git_commit
from sagin_bench.scenario import Scenario, load_scenario
from sagin_bench.scenario.splits import TRAINING_FIRST, VALIDATION

from .a2c import LossWeights, NonFiniteLoss, UpdateStats, a2c_update, optimiser
from .checkpoint import (
    WRITE_COMMITTED,
    CheckpointError,
    check_like,
    check_output,
    kind_name,
    load,
    policy_from_record,
    policy_record,
    rng_states,
    save_atomic,
    set_rng_states,
    write_json_atomic,
    write_text_atomic,
)
from .lagrangian import BONUS_CREDITS, LAMBDA_MAX, PACED_MAX, DemandMultipliers, PacedMultipliers
from .methods import METHODS, Carry, Method
from .policy_log import write_compact_log
from .rollout import Collector, EpisodeStats, action_space, demand_bits, play_episode
from .tokens import token_dim
from .validation import COLUMNS as VALIDATION_COLUMNS
from .validation import BestValidated, validation_score

FRESH_INSTANCE_BASE = TRAINING_FIRST
"""``--train-instances fresh``: episode e plays instance FRESH_INSTANCE_BASE + e, a training instance
(sagin_bench/scenario/splits.py)."""
CONSTRAINTS = ("paced", "lagrangian", "none")
TRAIN_INSTANCES = ("fixed", "fresh")


def _opt(default: Any, help: str, choices: Sequence[str] | None = None) -> Any:
    return field(default=default, metadata={"help": help, "choices": choices})


@dataclass(frozen=True)
class TrainConfig:
    """Every hyperparameter of a run (the paper's MARL table where it gives one)."""

    method: str = _opt("neurcomm", "one of the six methods", tuple(METHODS))
    scenario: str = _opt("paper", "scenario family")
    instance: int = _opt(0, "instance of the family")
    alpha: float = _opt(0.9, "spatial discount of M23 (the paper: 0.8, 0.9, 1.0)")
    gamma: float = _opt(0.99, "temporal discount of M24")
    gae_lambda: float = _opt(1.0, "lambda of the GAE targets (1: M24's bootstrapped returns)")
    normalise_advantage: int = _opt(1, "1: advantages normalised per UAV over each rollout; 0: raw")
    popart_rate: float = _opt(0.01, "step of the critic's PopArt target statistics")
    entropy_beta: float = _opt(0.01, "entropy bonus weight beta (on the sum of the heads' entropies)")
    entropy_final: float = _opt(1.0, "beta at --steps env-steps as a fraction of --entropy-beta, falling linearly "
                                     "from the start (1: constant)")
    lr_actor: float = _opt(1e-2, "Adam learning rate of encoders, LSTM and actor heads")
    lr_critic: float = _opt(3e-3, "Adam learning rate of the critic head")
    value_coef: float = _opt(0.1, "weight of the critic loss in the summed loss")
    critic_time: int = _opt(0, "1: the critic also reads the slot's time n / N and its square (a finite horizon's "
                               "return depends on the time left); 0: the paper's critic V(h, neighbours' actions)")
    grad_clip: float = _opt(5.0, "global gradient-norm clip")
    grad_ratio_every: int = _opt(20, "measure the critic/actor gradient ratio on shared layers every this many updates")
    rollout: int = _opt(20, "slots per rollout (one update each; bootstrapped where it cuts an episode)")
    num_envs: int = _opt(16, "copies B of the instance stepped together")
    hidden: int = _opt(64, "encoder and LSTM width H")
    ris_mode: str = _opt("aligned", "RIS action: full (M phases), gradient (2 slopes), aligned (none)", RIS_MODES)
    observation: str = _opt("extended", "local (own cell, level, slot) or extended (+ GTs' offsets and demand)",
                            OBSERVATION_MODES)
    slot_choices: int = _opt(4, "durations of the slot head, evenly spaced on [t_min, t_max]")
    mask_votes: int = _opt(1, "1: no votes for GTs whose demand is met (extended observation only)")
    share_weights: int = _opt(1, "1: one set of encoder, LSTM and actor weights for every UAV; 0: per-UAV weights")
    gt_heads: int = _opt(1, "1: GT-scored vote and toward-the-vote moves (extended observation only)")
    size_free: int = _opt(0, "1: GT-token observation, every weight shared: the policy plays any J and K "
                             "(needs --gt-heads 1 and --share-weights 1, not --ris-mode full)")
    reward: str = _opt("paper", "M22 (paper) or demand_aware", REWARD_MODES)
    reward_scale: float = _opt(1e-7, "multiplies M22 (bits/J): 1e-7 gives rewards in 0.1 Mbit/J, O(0.1..3)")
    constraint: str = _opt("paced", "C2 by per-GT multipliers evolved in every episode and fed to the policy "
                                    "(paced, lagrangian.PacedMultipliers), by multipliers across episodes "
                                    "(lagrangian: per GT on a fixed instance, pooled with a tolerance on fresh ones) "
                                    "or ignored (none)", CONSTRAINTS)
    bonus_credit: str = _opt("fleet", "who is paid the multipliers' demand term: every UAV alike (fleet) or the UAVs "
                                      "that voted for each GT, J / n_voters each (voters)", BONUS_CREDITS)
    dual_step: float = _opt(0.5, "paced: the dual step eta per window")
    dual_window: int = _opt(5, "paced: slots T0 per dual step")
    lagrange_lr: float = _opt(0.05, "dual step of the multipliers per finished episode")
    lagrange_init: float = _opt(1.0, "initial multipliers (at most 100, the multipliers' cap)")
    lagrange_target: float = _opt(0.02, "mean relative demand shortfall the shared multiplier of fresh instances "
                                        "tolerates (delta in [0, 1))")
    train_instances: str = _opt("fixed", "fixed: --instance; fresh: a new instance every episode (>= 1000)",
                                TRAIN_INSTANCES)
    mix: str = _opt("", "families (names or TOML paths, comma-separated) trained in turn: episode e plays member "
                        "e mod M (size-free policies, --train-instances fresh, --scenario a member: default the "
                        "first; each member's slot count a multiple of --rollout). Empty: --scenario alone")
    seed: int = _opt(0, "seed of torch, numpy and random")
    steps: int = _opt(100_000, "env-steps to train (slots x copies)")
    device: str = _opt("cpu", "torch device (cpu, cuda)")
    threads: int = _opt(0, "torch CPU threads (0: torch's default)")
    eval_every: int = _opt(1, "greedy evaluation every this many episodes")
    validate_every: int = _opt(0, "validation score (greedy and drawn, agents.validation) every this many episodes "
                                  "(0: never)")
    validation_instances: int = _opt(5, "validation instances 100, 101, ... the validation score plays")
    patience: int = _opt(0, "with --validate-every: stop after this many validations in a row without a better "
                            "C2-first score (agents.validation.c2_first_key; 0: train to --steps). Either way the "
                            "exported policy is the best validated one")
    checkpoint_every: int = _opt(10, "checkpoint every this many updates (and at the end)")

    def check(self) -> None:
        """Refuse values out of range or of the wrong type (a configuration read from a checkpoint), naming the flag."""
        for f in fields(self):
            value, flag = getattr(self, f.name), "--" + f.name.replace("_", "-")
            want = (int, float) if type(f.default) is float else type(f.default)
            if isinstance(value, bool) or not isinstance(value, want):
                raise InputError("agents.train", flag, f"must be {kind_name(type(f.default))} (got {value!r:.40})")
            if f.metadata["choices"] and value not in f.metadata["choices"]:
                raise InputError("agents.train", flag, f"must be one of {', '.join(f.metadata['choices'])}")
        positive = ("rollout", "num_envs", "hidden", "eval_every", "checkpoint_every", "steps", "slot_choices",
                    "grad_ratio_every", "dual_window")
        for name in positive:
            if getattr(self, name) < 1:
                raise InputError("agents.train", f"--{name.replace('_', '-')}", "must be >= 1")
        for name, limit in SIZE_LIMITS.items():
            if getattr(self, name) > limit:
                raise InputError("agents.train", f"--{name.replace('_', '-')}", f"must be <= {limit}")
        if self.rollout * self.num_envs > MAX_ROLLOUT_SLOTS:
            raise InputError("agents.train", "--rollout/--num-envs", f"a rollout of {self.rollout} slots x "
                             f"{self.num_envs} copies exceeds {MAX_ROLLOUT_SLOTS} slot-copies")
        check_device(self.device, "agents.train", "--device")
        for name in ("alpha", "gamma", "gae_lambda", "popart_rate", "entropy_final"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError("agents.train", f"--{name.replace('_', '-')}", "must be in [0, 1]")
        for name in ("entropy_beta", "lr_actor", "lr_critic", "value_coef", "grad_clip", "reward_scale",
                     "lagrange_lr", "lagrange_init", "dual_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InputError("agents.train", f"--{name.replace('_', '-')}", "must be a finite number >= 0")
        cap = PACED_MAX if self.constraint == "paced" else LAMBDA_MAX
        if self.lagrange_init > cap:
            raise InputError("agents.train", "--lagrange-init", f"must be <= {cap:g}, the multipliers' cap")
        if self.size_free and not (self.gt_heads and self.share_weights and self.observation == "extended"
                                   and self.ris_mode != "full"):
            raise InputError("agents.train", "--size-free", "needs --gt-heads 1, --share-weights 1, the extended "
                             "observation and --ris-mode aligned or gradient")
        if not 0.0 <= self.lagrange_target < 1.0:
            raise InputError("agents.train", "--lagrange-target", "must be in [0, 1)")
        if not self.validate_every >= 0 or not 1 <= self.validation_instances <= len(VALIDATION):
            raise InputError("agents.train", "--validate-every/--validation-instances",
                             f"must be >= 0 and in [1, {len(VALIDATION)}]")
        if self.instance < 0 or self.threads < 0 or self.patience < 0:
            raise InputError("agents.train", "--instance/--threads/--patience", "must be >= 0")
        if self.mix and not (self.size_free and self.train_instances == "fresh"
                             and self.scenario in self.members):
            raise InputError("agents.train", "--mix", "needs --size-free 1, --train-instances fresh and --scenario "
                             f"one of its members ({', '.join(self.members)})")
        if self.patience and not self.validate_every:
            raise InputError("agents.train", "--patience", "needs --validate-every > 0 (it counts validations)")

    @property
    def members(self) -> list[str]:
        """The families trained on: ``--mix``'s members in order, else ``[--scenario]``."""
        return [m.strip() for m in self.mix.split(",")] if self.mix else [self.scenario]

    def env_options(self, record: bool) -> EnvOptions:
        return EnvOptions(ris_mode=self.ris_mode, observation=self.observation, reward=self.reward,  # type: ignore[arg-type]
                          reward_scale=self.reward_scale, record=record)

    def loss_weights(self, grad_ratio: bool = False, env_steps: int = 0) -> LossWeights:
        """The update's weights after ``env_steps`` of the run (beta annealed by ``entropy_final``)."""
        beta = self.entropy_beta * (1.0 + (self.entropy_final - 1.0) * min(env_steps / max(self.steps, 1), 1.0))
        return LossWeights(self.gamma, self.alpha, beta, self.value_coef, self.grad_clip,
                           self.gae_lambda, bool(self.normalise_advantage), self.popart_rate, grad_ratio)


def with_defaults(config: dict[str, Any]) -> dict[str, Any]:
    """A stored configuration with every ``TrainConfig`` field it lacks at its default: fields are added with the
    default that keeps the recipe as it was, so a configuration written before a field existed still reads as
    what it ran (a missing ``constraint`` reads as ``lagrangian``; ``lagrange_target`` is the exception: no value
    of it gives the shared multiplier's former dual rule, so ``Trainer.resume`` refuses such a fresh-instance run;
    per-GT multipliers never read it)."""
    legacy = {"constraint": "lagrangian"}        # runs from before the paced multipliers had pooled or per-GT ones
    return dataclasses.asdict(TrainConfig()) | legacy | config


SIZE_LIMITS = {"hidden": 4096, "num_envs": 65_536, "rollout": 100_000, "threads": 1024}
"""Largest network width, batch, rollout and thread count a run may ask for (beyond them memory runs out first)."""
MAX_ROLLOUT_SLOTS = 2**24
"""Most slot-copies (rollout x num_envs) one rollout buffer may hold."""


HEADS = ("move_h", "move_v", "ma", "vote", "slot", "ris")
LOG_COLUMNS = ("episode", "env_steps", "updates", "mean_reward", "lagrangian", "train_c2_satisfied_fraction",
               "multiplier_mean", "multiplier_max", "multiplier_positive_fraction", "spatial_reward", "mean_degree",
               "td_error", "advantage_error", "explained_variance", "grad_ratio", "entropy",
               *(f"entropy_{h}" for h in HEADS), "greedy_mean_reward", "greedy_energy_per_bit_j",
               "greedy_c2_satisfied_fraction", *VALIDATION_COLUMNS, "wall_time_s")


class TrainingError(RuntimeError):
    """Training stopped (a non-finite loss); the message is one line."""


def dual_rule(cfg: TrainConfig) -> tuple[float, int, float] | None:
    """The paced multipliers' (step, window, init) the policy trains and plays with, or None."""
    return (cfg.dual_step, cfg.dual_window, cfg.lagrange_init) if cfg.constraint == "paced" else None


def build_policy(cfg: TrainConfig, env: BatchedEnv) -> Method:
    """The method ``cfg.method`` sized for ``env`` (its observation and action space)."""
    space = action_space(env, bool(cfg.mask_votes), cfg.slot_choices, bool(cfg.gt_heads), bool(cfg.size_free))
    dual = dual_rule(cfg)
    gts = env.scenario.num_gts
    obs_dim = token_dim(gts) if cfg.size_free else env.obs_dim + (gts if dual else 0)
    return METHODS[cfg.method](env.num_uavs, obs_dim, space, cfg.hidden, shared=bool(cfg.share_weights),
                               dual=dual, critic_time=bool(cfg.critic_time)).to(env.device)


class Trainer:
    """One training run; ``out`` None keeps it in memory (the solvers' brief training).

    Args:
        cfg: the run's configuration.
        out: the run folder (checkpoint, config, logs), or None.
        scenario: the instance (default: ``load_scenario(cfg.scenario, cfg.instance)``).
        episode: the fresh-instance episode the training copies start in (a resumed ``--mix`` run's, so that its
            state has the sizes of that episode's member).
    """

    def __init__(self, cfg: TrainConfig, out: Path | None = None, scenario: Scenario | None = None,
                 episode: int = 0) -> None:
        cfg.check()
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.cfg, self.out = cfg, out
        self.scenario = scenario or load_scenario(cfg.scenario, cfg.instance)
        evaluated = [self.scenario if m == cfg.scenario else load_scenario(m, cfg.instance) for m in cfg.members]
        if cfg.mix:
            check_mix(cfg, evaluated)
        random.seed(cfg.seed)
        np.random.seed(cfg.seed)
        torch.manual_seed(cfg.seed)
        fresh = cfg.train_instances == "fresh"
        env = self.training_env(episode) if fresh else BatchedEnv(self.scenario, cfg.num_envs,
                                                                   cfg.env_options(record=False), device=cfg.device)
        self.eval_envs = [BatchedEnv(sc, 1, cfg.env_options(record=True), device=cfg.device) for sc in evaluated]
        """One greedy-evaluation copy per member (``members``), each of instance ``cfg.instance``."""
        self.policy = build_policy(cfg, env)
        self.optim = optimiser(self.policy, cfg.lr_actor, cfg.lr_critic)
        self.multipliers: DemandMultipliers | PacedMultipliers | None = None
        if cfg.constraint == "paced":
            self.multipliers = PacedMultipliers(cfg.dual_step, cfg.dual_window, cfg.lagrange_init)
        elif cfg.constraint == "lagrangian":
            self.multipliers = DemandMultipliers(demand_bits(env), cfg.lagrange_lr, cfg.lagrange_init, shared=fresh,
                                                 target=cfg.lagrange_target)
        self.collector = Collector(env, self.policy, self.multipliers, self.training_env if fresh else None,
                                   cfg.bonus_credit)
        self.best = BestValidated(self.policy.state_dict())
        """The best validated policy so far (``--validate-every``), the one ``export`` writes."""
        self.env_steps = self.updates = self.episodes = 0
        self.wall_time_s = 0.0
        self.grad_ratio = math.nan
        """The last measured critic/actor gradient ratio on the shared layers."""
        self.last_stats: UpdateStats | None = None
        self._writer: Any = None
        self.git_commit = git_commit()
        """The checkout's commit when this process built the run (what its code is)."""

    @property
    def env(self) -> BatchedEnv:
        """The training copies (the current episode's instance)."""
        return self.collector.env

    @property
    def eval_env(self) -> BatchedEnv:
        """The greedy-evaluation copy of the run's instance (``--scenario``)."""
        return self.eval_envs[self.cfg.members.index(self.cfg.scenario)]

    def training_env(self, episode: int) -> BatchedEnv:
        """``--train-instances fresh``: the copies of episode ``episode``'s instance (fresh instance
        FRESH_INSTANCE_BASE + e of member e mod M)."""
        members = self.cfg.members
        sc = load_scenario(members[episode % len(members)], FRESH_INSTANCE_BASE + episode)
        return BatchedEnv(sc, self.cfg.num_envs, self.cfg.env_options(record=False), device=self.cfg.device)

    # ---- checkpoints ------------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """Everything needed to continue exactly (a rollout boundary)."""
        env, col = self.env, self.collector
        return {"config": dataclasses.asdict(self.cfg), "policy": self.policy.state_dict(),
                "optimiser": self.optim.state_dict(), "rng": rng_states(),
                "counters": {"env_steps": self.env_steps, "updates": self.updates, "episodes": self.episodes,
                             "wall_time_s": self.wall_time_s, "grad_ratio": self.grad_ratio},
                "env": {"cells": env.cells, "levels": env.levels, "slot_index": env.slot_index,
                        "bits_per_gt": env.bits_per_gt, "energy_per_uav_j": env.energy_per_uav_j},
                "collector": {"obs": col.obs, "adj": col.adj, "episode_reward": col.episode_reward,
                              "episode_index": col.episode_index, "carry": dataclasses.asdict(col.carry)},
                "multipliers": self._multiplier_state(), "best": self.best.state()}

    def _multiplier_state(self) -> torch.Tensor:
        """The multipliers' state: ``[K]`` / ``[1]`` values, or paced ``[2, B, K]`` values and window starts."""
        m = self.multipliers
        if isinstance(m, PacedMultipliers):
            return torch.stack((m.values, m.window_start))
        return m.values if m else torch.zeros(0)

    def restore(self, state: dict[str, Any]) -> None:
        """Continue from ``state()``'s output."""
        dev = self.env.device
        self.policy.load_state_dict(state["policy"])
        self.optim.load_state_dict(state["optimiser"])
        set_rng_states(state["rng"])
        c = state["counters"]
        self.env_steps, self.updates, self.episodes = c["env_steps"], c["updates"], c["episodes"]
        self.wall_time_s, self.grad_ratio = c["wall_time_s"], c["grad_ratio"]
        self.best.restore(state["best"])
        col = state["collector"]
        self.collector.episode_index = col["episode_index"]
        if self.cfg.train_instances == "fresh":
            self.collector.switch_to(self.training_env(col["episode_index"]))
        if isinstance(self.multipliers, PacedMultipliers):
            self.multipliers.start(demand_bits(self.env).to(dev), self.env.num_envs, self.env.scenario.num_slots)
            self.multipliers.values, self.multipliers.window_start = (v.to(dev) for v in state["multipliers"].unbind())
        elif self.multipliers:
            self.multipliers.values = state["multipliers"].clone()
        e = state["env"]
        self.env.cells, self.env.levels = e["cells"].to(dev), e["levels"].to(dev)
        self.env.slot_index = e["slot_index"]
        self.env.bits_per_gt, self.env.energy_per_uav_j = e["bits_per_gt"].to(dev), e["energy_per_uav_j"].to(dev)
        self.collector.obs, self.collector.adj = col["obs"].to(dev), col["adj"].to(dev)
        self.collector.episode_reward = col["episode_reward"]
        self.collector.carry = Carry(**{k: v.to(dev) for k, v in col["carry"].items()})

    def init_policy(self, path: Path) -> None:
        """Start from the weights of the policy file ``path`` (``--init-policy``, e.g. a cloned policy of
        ``agents.bc``); it must be the same method at the same sizes. The critic's PopArt statistics come with it."""
        source = policy_from_record(load(path), str(path))
        check_like(source.state_dict(), self.policy.state_dict(), str(path), "state")
        self.policy.load_state_dict(source.state_dict())

    def save(self) -> None:
        if self.out is not None:
            save_atomic(self.state(), self.out / "checkpoint.pt")

    @classmethod
    def resume(cls, out: Path, steps: int | None = None, scenario: Scenario | None = None) -> Trainer:
        """Reopen the run in ``out`` (its saved configuration, fields it lacks at their defaults; ``steps`` may
        extend it unless the entropy bonus anneals over the run's steps; ``scenario`` as in ``Trainer``)."""
        source = str(out / "checkpoint.pt")
        state = load(out / "checkpoint.pt")
        if isinstance(state.get("config"), dict):
            stored = state["config"]
            if (stored.get("train_instances") == "fresh" and stored.get("constraint", "lagrangian") == "lagrangian"
                    and "lagrange_target" not in stored):
                raise CheckpointError(source, "config.lagrange_target", "a fresh-instance run from before the shared "
                                      "multiplier's tolerance: its dual rule no longer exists, train it anew")
            state["config"] = with_defaults(stored)
        check_like(state.get("config"), dataclasses.asdict(TrainConfig()), source, "config")
        cfg = TrainConfig(**state["config"])
        try:
            cfg.check()
        except InputError as err:
            raise CheckpointError(source, f"config.{err.key.lstrip('-').replace('-', '_')}", err.message) from None
        if steps is not None and steps != cfg.steps and cfg.entropy_final != 1.0:
            raise InputError(source, "--steps", f"cannot move the end of a run whose entropy bonus anneals over its "
                                                f"{cfg.steps} steps (--entropy-final {cfg.entropy_final})")
        if steps is not None:
            cfg = dataclasses.replace(cfg, steps=steps)
        saved = state.get("collector", {}).get("episode_index") if isinstance(state.get("collector"), dict) else None
        mid_mix = saved if cfg.mix and isinstance(saved, int) and saved >= 0 else 0    # else check_like refuses it
        trainer = cls(cfg, out, scenario, episode=mid_mix)
        state.setdefault("best", trainer.best.state())     # a run from before validated snapshots: none yet
        check_like(state, trainer.state(), source)        # the content must fit the network the config builds
        trainer.restore(state)
        trainer._truncate_log()
        return trainer

    # ---- logging ----------------------------------------------------------------------------------

    def _truncate_log(self) -> None:
        """Drop log rows written after the checkpoint (they will be written again), by an atomic rewrite; a log
        that ends at the checkpoint is left untouched."""
        path = self.out / "log.csv" if self.out else None
        if path is None or not path.exists():
            return
        with path.open() as f:
            rows = list(csv.DictReader(f))
        kept = [r for r in rows if int(r["episode"]) <= self.episodes]
        if len(kept) == len(rows):
            return
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, LOG_COLUMNS)
        writer.writeheader()
        writer.writerows(kept)
        write_text_atomic(text.getvalue(), path)

    def _log(self, row: dict[str, Any]) -> None:
        if self.out is None:
            return
        path = self.out / "log.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            writer = csv.DictWriter(f, LOG_COLUMNS)
            if new:
                writer.writeheader()
            writer.writerow(row)
        if self._writer is None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:            # tensorboard is optional: the CSV is always written
                self._writer = False
            else:
                self._writer = SummaryWriter(str(self.out / "tb"))
        if self._writer:
            tags = {"charts/mean_reward": "mean_reward", "charts/spatial_reward": "spatial_reward",
                    "charts/lagrangian": "lagrangian",
                    "charts/train_c2_satisfied_fraction": "train_c2_satisfied_fraction",
                    "charts/multiplier_mean": "multiplier_mean", "charts/mean_degree": "mean_degree",
                    "losses/td_error": "td_error", "losses/advantage_error": "advantage_error",
                    "losses/explained_variance": "explained_variance", "losses/grad_ratio": "grad_ratio",
                    "losses/entropy": "entropy", **{f"losses/entropy_{h}": f"entropy_{h}" for h in HEADS},
                    "charts/greedy_energy_per_bit_j": "greedy_energy_per_bit_j",
                    "charts/greedy_c2_satisfied_fraction": "greedy_c2_satisfied_fraction"}
            for tag, key in tags.items():
                if row[key] != "":
                    self._writer.add_scalar(tag, float(row[key]), row["episode"])

    def greedy_score(self, policy: Method | None = None) -> dict[str, float]:
        """The greedy episode of ``policy`` (default: the one training) on instance ``cfg.instance`` of every
        member, scored by the evaluator (the one judge): each entry the mean over the members (inf energy per bit
        when a member delivered no bits)."""
        rows = []
        for env in self.eval_envs:
            plan, mean_reward = play_episode(policy or self.policy, env)
            ev = evaluate(env.scenario, plan)
            rows.append({"greedy_mean_reward": mean_reward,
                         "greedy_energy_per_bit_j": ev.energy_per_bit_j if ev.energy_per_bit_j is not None
                         else math.inf, "greedy_c2_satisfied_fraction": ev.c2_satisfied_fraction})
        return mean_over_members(rows)

    def validation_score(self) -> dict[str, float]:
        """``agents.validation``'s C2-first score on each member's first ``validation_instances`` validation
        instances (greedy and drawn with the run's seed), each column the mean over the members: with equal
        instance counts the feasible share and the mean shortfall are those of all the members' instances pooled,
        the µJ/bit the members' means averaged (inf when a member delivered no bits)."""
        instances = list(VALIDATION)[:self.cfg.validation_instances]
        return mean_over_members([validation_score(self.policy, member, instances,
                                                   self.cfg.env_options(record=True), self.cfg.seed)
                                  for member in self.cfg.members])

    def stochastic_score(self, seeds: Sequence[int]) -> dict[str, float]:
        """The policy played as the runner's solver plays it: one episode drawn from it per seed of ``seeds``
        (torch's generator seeded with the seed; the caller's generator state is kept) on the run's instance, each
        scored by the evaluator. Returns the mean energy per bit (J/bit, over the episodes that delivered bits;
        inf when none did), the mean C2 satisfied fraction and the fraction of C2-feasible episodes."""
        energy, satisfied = [], []
        with torch.random.fork_rng():
            for seed in seeds:
                torch.manual_seed(seed)
                plan, _ = play_episode(self.policy, self.eval_env, greedy=False)
                ev = evaluate(self.scenario, plan)
                if ev.energy_per_bit_j is not None:
                    energy.append(ev.energy_per_bit_j)
                satisfied.append(ev.c2_satisfied_fraction)
        return {"stochastic_energy_per_bit_j": float(np.mean(energy)) if energy else math.inf,
                "stochastic_c2_satisfied_fraction": float(np.mean(satisfied)),
                "stochastic_c2_feasible_fraction": float(np.mean([f == 1.0 for f in satisfied]))}

    def _episode_row(self, episode: EpisodeStats, stats: UpdateStats) -> dict[str, Any]:
        """A log row's training part: the finished episode and the update that ended it."""
        lam = episode.multipliers if episode.multipliers.numel() else torch.zeros(1, dtype=torch.float64)
        return {"episode": self.episodes, "env_steps": self.env_steps, "updates": self.updates,
                "mean_reward": episode.mean_reward, "lagrangian": episode.lagrangian,
                "train_c2_satisfied_fraction": episode.c2_satisfied_fraction,
                "multiplier_mean": float(lam.mean()), "multiplier_max": float(lam.max()),
                "multiplier_positive_fraction": float((lam > 0).to(torch.float64).mean()),
                "spatial_reward": stats.spatial_reward, "mean_degree": stats.mean_degree,
                "td_error": stats.td_error, "advantage_error": stats.advantage_error,
                "explained_variance": stats.explained_variance, "grad_ratio": self.grad_ratio,
                "entropy": stats.entropy, **{f"entropy_{h}": stats.head_entropy.get(h, "") for h in HEADS}}

    # ---- the loop ---------------------------------------------------------------------------------

    @property
    def stopped(self) -> bool:
        """Whether ``--patience`` validations in a row have not beaten the best one (training is over)."""
        return bool(self.cfg.patience) and self.best.stale >= self.cfg.patience

    def train(self, progress: bool = False) -> None:
        """Run updates until ``cfg.steps`` env-steps or until ``stopped``; checkpoint every ``checkpoint_every``
        updates and at the end.

        Raises:
            TrainingError: a non-finite loss (nothing after the last checkpoint is kept).
        """
        cfg = self.cfg
        per_update = cfg.rollout * cfg.num_envs
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            write_json_atomic(dataclasses.asdict(cfg), self.out / "config.json")
        bar = tqdm(total=cfg.steps, initial=min(self.env_steps, cfg.steps), unit="env-step", disable=not progress,
                   dynamic_ncols=True)
        while self.env_steps < cfg.steps and not self.stopped:
            start = time.perf_counter()
            rollout = self.collector.collect(cfg.rollout)
            measure = self.updates % cfg.grad_ratio_every == 0
            try:
                stats = a2c_update(self.policy, self.optim, rollout, cfg.loss_weights(measure, self.env_steps))
            except NonFiniteLoss as err:
                bar.close()
                where = f"; the last good checkpoint is {self.out / 'checkpoint.pt'}" if self.out else ""
                raise TrainingError(f"update {self.updates + 1}: {err}{where}") from None
            self.env_steps += per_update
            self.updates += 1
            self.last_stats = stats
            if measure:
                self.grad_ratio = stats.grad_ratio
            score: dict[str, float] | None = None
            rows: list[dict[str, Any]] = []
            for episode in self.collector.finished:
                self.episodes += 1
                rows.append({**self._episode_row(episode, stats), "greedy_mean_reward": "",
                             "greedy_energy_per_bit_j": "", "greedy_c2_satisfied_fraction": "",
                             **dict.fromkeys(VALIDATION_COLUMNS, "")})
                row = rows[-1]
                if self.out is not None and self.episodes % cfg.eval_every == 0:
                    score = score or self.greedy_score()
                    row.update(score)
                if self.out is not None and cfg.validate_every and self.episodes % cfg.validate_every == 0:
                    validation = self.validation_score()
                    row.update(validation)
                    self.best.offer(validation, self.policy.state_dict(), self.episodes)
            self.wall_time_s += time.perf_counter() - start
            for row in rows:
                self._log({**row, "wall_time_s": self.wall_time_s})
            bar.update(min(per_update, cfg.steps - bar.n))
            bar.set_postfix(episode=self.episodes, td_error=f"{stats.td_error:.3g}")
            if self.updates % cfg.checkpoint_every == 0 or self.env_steps >= cfg.steps or self.stopped:
                self.save()
        bar.close()
        if self._writer:
            self._writer.close()

    def exported_policy(self) -> Method:
        """The policy ``export`` writes: the best validated one when a validation ran, else the current one."""
        if not self.best.episode:
            return self.policy
        policy = copy.deepcopy(self.policy)
        policy.load_state_dict(self.best.weights)
        return policy

    def export(self, path: Path, command: str) -> None:
        """Write the exported policy (float16) to ``path``, its provenance to ``path`` with ``.json`` and, when the
        run validated, its committed log (``agents.policy_log``) to ``path`` with ``.log.csv``."""
        sc = self.scenario
        meta = {"family": sc.family, "instance": sc.instance, "ris_mode": self.cfg.ris_mode,
                "observation": self.cfg.observation, "alpha": self.cfg.alpha, "seed": self.cfg.seed,
                "env_steps": self.env_steps, "train_instances": self.cfg.train_instances,
                "constraint": self.cfg.constraint, "size_free": bool(self.cfg.size_free),
                "multipliers": self.multipliers.values.tolist() if isinstance(self.multipliers, DemandMultipliers)
                else [], "validated_episode": self.best.episode}
        if self.cfg.mix:
            meta["mix"] = [env.scenario.family for env in self.eval_envs]
        policy = self.exported_policy()
        save_atomic(policy_record(policy, meta), path)
        provenance = {"command": command, "git_commit": self.git_commit, "seed": self.cfg.seed,
                      "env_steps": self.env_steps, "updates": self.updates, "episodes": self.episodes,
                      "stopped_early": self.stopped, "validated_episode": self.best.episode,
                      "torch": torch.__version__, "config": dataclasses.asdict(self.cfg),
                      "greedy": self.greedy_score(policy)}
        write_json_atomic(provenance, path.with_suffix(".json"))
        if self.best.episode and self.out is not None:
            write_compact_log(self.out / "log.csv", self.best.episode, path.with_suffix(".log.csv"))


def check_mix(cfg: TrainConfig, members: Sequence[Scenario]) -> None:
    """Refuse a ``--mix`` a rollout cannot span: a rollout's buffers have one size, so each member's episode must
    end at a rollout boundary (its slot count N a multiple of ``--rollout``)."""
    for name, sc in zip(cfg.members, members, strict=True):
        if sc.num_slots % cfg.rollout:
            raise InputError("agents.train", "--mix", f"member {name} has N = {sc.num_slots} slots, not a multiple "
                             f"of --rollout {cfg.rollout}: an episode of another size must start at a rollout "
                             "boundary")


def mean_over_members(rows: Sequence[dict[str, float]]) -> dict[str, float]:
    """Each key's mean over the members' scores (one member: its score)."""
    return {key: float(np.mean([row[key] for row in rows])) for key in rows[0]}


def config_argv(cfg: TrainConfig) -> list[str]:
    """The ``agents.train`` flags that reproduce ``cfg``: ``--method``, ``--scenario`` and every field that differs
    from its default."""
    argv = ["--method", cfg.method, "--scenario", cfg.scenario]
    for f in fields(TrainConfig):
        if f.name not in ("method", "scenario") and getattr(cfg, f.name) != f.default:
            argv += ["--" + f.name.replace("_", "-"), str(getattr(cfg, f.name))]
    return argv


PROG = "python -m agents.train"


def _given(argv: Sequence[str] | None, flag: str) -> bool:
    """Whether ``flag`` is on the command line (``argv``, default ``sys.argv``)."""
    return any(a == flag or a.startswith(flag + "=") for a in (argv or sys.argv[1:]))


def _parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    for f in fields(TrainConfig):
        p.add_argument("--" + f.name.replace("_", "-"), type=cli_int if type(f.default) is int else type(f.default),
                       default=f.default,
                       choices=f.metadata["choices"], help=f"{f.metadata['help']} (default {f.default})")
    p.add_argument("--out", type=Path, required=True, help="run folder")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    p.add_argument("--export", type=Path, default=None, help="write the final policy (float16) and provenance here")
    p.add_argument("--init-policy", type=Path, default=None,
                   help="start from this policy file's weights (e.g. agents.bc's cloned policy; not with --resume)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(WRITE_COMMITTED, action="store_true",
                   help="allow --out or --export under agents/checkpoints (make retrain)")
    return p


@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    command = "python -m agents.train " + shlex.join(sys.argv[1:] if argv is None else list(argv))
    check_output(args.out, PROG, "--out", args.write_committed, folder=True)
    if args.export is not None:
        check_output(args.export, PROG, "--export", args.write_committed, siblings=(".json", ".log.csv"))
    if args.resume and args.init_policy is not None:
        raise InputError("agents.train", "--init-policy", "a resumed run continues from its checkpoint")
    if args.resume:
        trainer = Trainer.resume(args.out, args.steps if _given(argv, "--steps") else None)
    else:
        held = [n for n in ("checkpoint.pt", "log.csv") if args.out is not None and (args.out / n).exists()]
        if held:
            raise InputError("agents.train", "--out", f"{args.out} holds a run already ({held[0]}): "
                             "--resume it, or choose another folder")
        values = {f.name: getattr(args, f.name) for f in fields(TrainConfig)}
        if args.mix and not _given(argv, "--scenario"):
            values["scenario"] = TrainConfig(mix=args.mix).members[0]     # the greedy evaluation's member
        cfg = TrainConfig(**values)
        trainer = Trainer(cfg, args.out)
        if args.init_policy is not None:
            trainer.init_policy(args.init_policy)
    try:
        trainer.train(progress=not args.quiet)
    except TrainingError as err:
        print(f"error: training stopped: {err}", file=sys.stderr)
        return 1
    if args.export is not None:
        trainer.export(args.export, command)
    summary = {"env_steps": trainer.env_steps, "updates": trainer.updates, "episodes": trainer.episodes,
               "stopped_early": trainer.stopped, "validated_episode": trainer.best.episode,
               "wall_time_s": round(trainer.wall_time_s, 3)}
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
