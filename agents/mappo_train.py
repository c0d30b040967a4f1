"""``python -m agents.mappo_train``: TorchRL MAPPO on a family's training instances, exported as the ``mappo`` policy.

    python -m agents.mappo_train --family paper --steps 300000 --seed 0 [--num-envs 64] [--out FILE.pt]
        [--write-committed] [--action-format multidiscrete|box] [--no-mask-votes] [--no-value-norm]
        [--constraint paced|none] [--validate-every 5] [--patience 4]

Each iteration collects one episode (N slots) of ``--num-envs`` copies of a fresh training instance
(``--first-instance`` + iteration: 1000, 1001, ...; the validation and test instances below 1000 are never
used), computes GAE advantages with TorchRL's centralised MAPPO critic (a ``MultiAgentMLP`` over every UAV's
observation) and runs ``--epochs`` epochs of ``ClipPPOLoss`` minibatches, on actions sampled from the policy
(``collect_episode``) and, by default, value targets normalised by ``ValueNorm``. The defaults are the recipe of
docs/marl.md (categorical heads over the ``multidiscrete`` format with a masked vote, ``RECIPE``).

``--constraint paced`` (the default) is MAPPO-Lagrangian: the in-house trainer's paced per-GT multipliers
(``PACED_DUAL``, reset every episode) run in the env (``agents.mappo_env.PacedC2``), their log1p(lambda_k) appended
to each UAV's observation and their demand term added to the reward, in training and in play; ``none`` is the
earlier recipe (a demand-share bonus, ``MappoConfig.demand_bonus``).

Every ``--validate-every`` iterations the actor is scored C2 first on validation instances 100-104 (greedy and
drawn, ``agents.validation``); the best one is kept (``BestValidated``) and exported, and ``--patience``
validations in a row without a better score end the run. It prints one JSON line per iteration (env-steps, reward,
energy per bit, C2-met share, explained variance, each action entry's entropy, the multipliers, the validation).

The policy is written (float16, ``agents.mappo.policy_record``) to ``--out`` (default ``out/mappo/FAMILY.pt``;
the committed ``agents/checkpoints/mappo/FAMILY.pt`` only with ``--write-committed``, which ``make mappo-policies``
passes) with the provenance JSON beside it (commit, budget, seed, command, training instances, the validated
iteration) and ``FAMILY.log.csv``, one row per validation (``agents.policy_log``'s columns). Every flag and the
output path are checked before training (one line, exit 2), and the files are written only at the end, each to a
temporary name then renamed: a run that fails leaves any earlier files as they were.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from sagin_bench.errors import ArgumentParser, InputError, cli_entry, cli_int
from sagin_bench.run import git_commit
from sagin_bench.scenario import Scenario, family_names, load_family, load_scenario
from sagin_bench.scenario.splits import TRAINING_FIRST, VALIDATION

from .checkpoint import WRITE_COMMITTED, check_output, save_atomic, write_json_atomic, write_text_atomic
from .mappo import MappoConfig, build_actor, policy_path, policy_record
from .policy_log import compact_frame

DEFAULT_OUT = Path("out/mappo")
"""Where a run's policy goes unless ``--out`` says otherwise (the committed ones need ``--write-committed``)."""

LOSS = {"clip_epsilon": 0.2, "entropy_coeff": 1e-2, "normalize_advantage": True}
"""``ClipPPOLoss`` settings (advantages normalised over the whole batch, every UAV together; ``--entropy-coeff``
overrides the bonus)."""
GAE = {"gamma": 0.99, "lmbda": 0.95}
RECIPE = {"epochs": 10, "minibatch": 1500, "lr": 7e-4}
"""The trainer's optimisation defaults (docs/marl.md, "The MAPPO recipe": each departure from BenchMARL's MAPPO
defaults with its measured reason)."""


class ValueNorm(torch.nn.Module):
    """A running normaliser of the value targets (MAPPO's value normalisation, Yu et al. 2022): the critic network
    predicts a normalised value v, this module returns ``v * std + mean`` (the value GAE and the loss read), and the
    trainer divides the critic's L2 loss by ``var`` so it is the squared error in normalised units. ``mean`` and
    ``var`` are debiased exponential moving averages over the iterations' targets (weight ``beta`` on the past).
    Disabled, it is the identity (mean 0, var 1).

    The statistics are plain tensors, not buffers: TorchRL's value estimator calls the critic under ``vmap`` with its
    parameters and buffers swapped in, where they would be copies that ``update`` does not reach.

    Args:
        enabled: whether it normalises.
        beta: weight of the past in the moving averages, in [0, 1).
    """

    def __init__(self, enabled: bool, beta: float = 0.95) -> None:
        super().__init__()
        if not 0.0 <= beta < 1.0:
            raise ValueError(f"ValueNorm: beta must be in [0, 1), got {beta}")
        self.enabled, self.beta = enabled, beta
        self._moments = (0.0, 0.0, 0.0)                # weighted sums of 1, x and x^2
        self.mean, self.var = torch.zeros(()), torch.ones(())

    def update(self, targets: torch.Tensor) -> None:
        """Fold one iteration's value targets (any shape) into the averages."""
        if not self.enabled:
            return
        b, x = self.beta, targets.detach().double()
        weight, first, second = (b * m + (1 - b) * float(v)
                                 for m, v in zip(self._moments, (1.0, x.mean(), x.square().mean()), strict=True))
        self._moments = (weight, first, second)
        mean = first / weight
        self.mean, self.var = torch.tensor(mean), torch.tensor(max(second / weight - mean ** 2, 1e-8))

    def forward(self, normalised: torch.Tensor) -> torch.Tensor:
        return normalised * self.var.sqrt() + self.mean if self.enabled else normalised


def _critic(env, cfg: MappoConfig, norm: ValueNorm):
    from tensordict.nn import TensorDictModule
    from torch import nn
    from torchrl.modules import MultiAgentMLP

    from sagin_bench.env.torchrl_env import GROUP

    from .mappo_env import observation_size

    net = MultiAgentMLP(n_agent_inputs=observation_size(env), n_agent_outputs=1, n_agents=env.num_uavs,
                        centralized=True, share_params=True, device=env.device, depth=cfg.depth,
                        num_cells=cfg.num_cells, activation_class=nn.Tanh)
    return TensorDictModule(nn.Sequential(net, norm), in_keys=[(GROUP, "observation")],
                            out_keys=[(GROUP, "state_value")])


def _episode_metrics(env) -> dict[str, float]:
    """Energy per bit (µJ/bit, fleet total over all copies) and the share of GTs whose demand is met."""
    core = env.core
    bits = core.bits_per_gt.sum()
    demand = torch.tensor(env.scenario.gts.demand_bits, dtype=torch.float64)
    met = (core.bits_per_gt >= demand).double().mean()
    return {"energy_per_bit_uj": float(core.energy_per_uav_j.sum() / bits * 1e6) if bits > 0 else math.inf,
            "c2_met_share": float(met)}


def _entry_entropies(actor, td, cfg: MappoConfig) -> torch.Tensor:
    """``[B, N, J, A]`` each action entry's entropy in the collected slots, nats (``box``: the base Normal's)."""
    from sagin_bench.env.torchrl_env import GROUP

    if cfg.action_format == "multidiscrete":
        return actor.get_dist(td).entry_entropies()
    return 0.5 * math.log(2 * math.pi * math.e) + td.get((GROUP, "scale")).log()


def collect_episode(env, actor):
    """One episode of every copy, ``[B, N]``, with actions SAMPLED from the policy (PPO is on-policy: TorchRL's
    ``env.rollout`` plays a ``ProbabilisticActor``'s mode unless the exploration type is random, as its collectors
    set it)."""
    from tensordict.nn import InteractionType, set_interaction_type

    with set_interaction_type(InteractionType.RANDOM):
        return env.rollout(env.max_steps, actor, break_when_any_done=True)


@dataclass(frozen=True)
class Validation:
    """When a run validates (``agents.validation``, C2 first) and when it stops.

    Args:
        every: validate every this many iterations (0: never; the run exports its last actor).
        patience: stop after this many validations in a row without a better score (0: train to the budget).
        instances: validation instances 100, 101, ... played (one greedy and one drawn episode each).
    """

    every: int = 5
    patience: int = 4
    instances: int = 5


@dataclass
class TrainResult:
    """What ``train`` returns."""

    actor: Any
    """The best validated actor (the last one when no validation ran)."""
    env: Any
    """The last iteration's env."""
    last: dict[str, Any]
    """The last iteration's log line."""
    rows: list[dict[str, float]] = field(default_factory=list)
    """One row per iteration: ``agents.policy_log``'s columns (``val_*`` NaN where it did not validate)."""
    best_iteration: int = 0
    """The iteration whose validation is the best (0: none ran)."""
    stopped_early: bool = False
    """``Validation.patience`` ended the run before its budget."""


def _multiplier_stats(td, env) -> dict[str, float]:
    """The paced multipliers of an episode (``PacedC2``): mean and max of lambda over slots, copies and GTs (read
    back from the observations' log1p features) and the share still positive at the episode's end; {} without."""
    from sagin_bench.env.torchrl_env import GROUP

    if not hasattr(env, "transform"):
        return {}
    k = env.scenario.num_gts
    lam = torch.expm1(td.get((GROUP, "observation"))[..., 0, -k:].double())
    return {"multiplier_mean": float(lam.mean()), "multiplier_max": float(lam.max()),
            "multiplier_positive_share": float((env.transform.multipliers.values > 0).double().mean())}


def _tensors(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The tensors of ``module``'s state dict (TorchRL's modules also keep sizes there)."""
    return {k: v for k, v in module.state_dict().items() if torch.is_tensor(v)}


def train(family: str | Scenario, steps: int, seed: int, num_envs: int, first_instance: int, epochs: int,
          minibatch: int, lr: float, cfg: MappoConfig, log=print,
          entropy_coeff: float = LOSS["entropy_coeff"], value_norm: bool = True,
          validation: Validation = Validation(every=0)) -> TrainResult:  # noqa: B008 - frozen
    """Train MAPPO (MAPPO-Lagrangian with ``cfg.constraint`` paced) on ``family``'s instances ``first_instance``,
    ``first_instance + 1``, ... (one per iteration; a ``Scenario`` is that one instance throughout).
    ``value_norm``: normalise the value targets (``ValueNorm``, with an L2 critic loss; else TorchRL's default
    smooth-L1 loss on the raw values). ``validation``: the C2-first validation on ``family``'s validation
    instances (a family name only) every few iterations, the best actor kept (``BestValidated``), and the stop."""
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    from sagin_bench.env.torchrl_env import GROUP

    from .mappo import actor_play
    from .validation import COLUMNS as VALIDATION_COLUMNS
    from .validation import BestValidated, validation_score

    if validation.every and not isinstance(family, str):
        raise ValueError("validation needs a family name (its validation instances)")
    torch.manual_seed(seed)
    env = cfg.make_env(family, first_instance, num_envs, False)
    norm = ValueNorm(value_norm)
    actor, critic = build_actor(env, cfg), _critic(env, cfg, norm)
    loss = ClipPPOLoss(actor, critic, **{**LOSS, "entropy_coeff": entropy_coeff},
                       **({"loss_critic_type": "l2"} if value_norm else {}))
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), sample_log_prob=(GROUP, "action_log_prob"),
                  value=(GROUP, "state_value"), done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, **GAE)
    optim = torch.optim.Adam(loss.parameters(), lr)
    names = env.layout.entry_names
    best = BestValidated(_tensors(actor))
    done_steps, iteration, start, line, rows = 0, 0, time.perf_counter(), {}, []
    while done_steps < steps:
        if iteration:
            env = cfg.make_env(family, first_instance + iteration, num_envs, False)
        with torch.no_grad():
            td = collect_episode(env, actor)
            metrics = _episode_metrics(env)
            shape = td.get(("next", GROUP, "reward")).shape
            for key in ("done", "terminated"):
                td.set(("next", GROUP, key), td.get(("next", key)).unsqueeze(-1).expand(shape))
            loss.value_estimator(td, params=loss.critic_network_params, target_params=loss.target_critic_network_params)
            target, value = td.get(loss.tensor_keys.value_target), td.get((GROUP, "state_value"))
            explained = float(1 - (target - value).var() / target.var().clamp_min(1e-12))
            norm.update(target)
            entropy = _entry_entropies(actor, td, cfg).reshape(-1, len(names)).mean(0)
        flat = td.reshape(-1)
        for _ in range(epochs):
            for idx in torch.randperm(flat.shape[0]).split(minibatch):
                out = loss(flat[idx])
                total = out["loss_objective"] + out["loss_critic"] / norm.var + out["loss_entropy"]
                optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optim.step()
        done_steps += td.numel()
        iteration += 1
        score = dict.fromkeys(VALIDATION_COLUMNS, math.nan)
        validated = bool(validation.every) and iteration % validation.every == 0
        if validated:
            score = validation_score(None, family, list(VALIDATION)[:validation.instances], None, seed,
                                     play=actor_play(actor, cfg))
            best.offer(score, _tensors(actor), iteration)
        line = {"iteration": iteration, "env_steps": done_steps, "instance": first_instance + iteration - 1,
                "mean_reward": float(td.get(("next", GROUP, "reward")).mean()), **metrics,
                "critic_explained_variance": explained,
                "entropy": {n: round(float(e), 4) for n, e in zip(names, entropy, strict=True)},
                **_multiplier_stats(td, env), "env_steps_per_s": done_steps / (time.perf_counter() - start),
                **(score if validated else {})}
        rows.append({"episode": iteration, "env_steps": done_steps, "updates": iteration,
                     "wall_time_s": time.perf_counter() - start, "explained_variance": explained,
                     **{f"entropy_{n}": float(e) for n, e in zip(names, entropy, strict=True)},
                     "mean_reward": line["mean_reward"], "train_c2_satisfied_fraction": metrics["c2_met_share"],
                     **_multiplier_stats(td, env), **score})
        log(json.dumps(line))
        if validation.patience and best.stale >= validation.patience:
            break
    if best.episode:
        actor.load_state_dict({**actor.state_dict(), **best.weights})
    return TrainResult(actor, env, line, rows, best.episode, done_steps < steps)


CONSTRAINT_CHOICES = ("paced", "none")
PACED_DUAL = {"dual_step": 0.5, "dual_window": 5, "lagrange_init": 1.0}
"""The paced multipliers' rule, the in-house trainer's default (``agents.train.TrainConfig``; a test checks they
agree)."""

MAX_EPOCHS = 1000
"""Most PPO epochs per iteration a run may ask for."""


def _check_args(args: argparse.Namespace) -> None:
    """Refuse, before any training, every flag out of range (one line naming the flag)."""
    from sagin_bench.scenario.model import MAX_INSTANCE

    from .train import MAX_ROLLOUT_SLOTS, SIZE_LIMITS

    bounds = {"--steps": (args.steps, 1, 2**40), "--num-envs": (args.num_envs, 1, SIZE_LIMITS["num_envs"]),
              "--first-instance": (args.first_instance, TRAINING_FIRST, MAX_INSTANCE),
              "--epochs": (args.epochs, 1, MAX_EPOCHS),
              "--minibatch": (args.minibatch, 1, MAX_ROLLOUT_SLOTS), "--threads": (args.threads, 1,
                                                                                  SIZE_LIMITS["threads"]),
              "--validate-every": (args.validate_every, 0, 2**20), "--patience": (args.patience, 0, 2**20)}
    for flag, (value, low, high) in bounds.items():
        if not low <= value <= high:
            why = " (instances 0..999 are kept for scoring)" if flag == "--first-instance" else ""
            raise InputError(PROG, flag, f"{value} is outside [{low}, {high}]{why}")
    if not (math.isfinite(args.lr) and args.lr > 0):
        raise InputError(PROG, "--lr", f"{args.lr} must be a finite number > 0")
    if not (math.isfinite(args.entropy_coeff) and args.entropy_coeff >= 0):
        raise InputError(PROG, "--entropy-coeff", f"{args.entropy_coeff} must be a finite number >= 0")
    if args.patience and not args.validate_every:
        raise InputError(PROG, "--patience", "needs --validate-every > 0 (it counts validations)")


PROG = "python -m agents.mappo_train"
SIBLINGS = (".json", ".log.csv")
"""The provenance and the committed log (``agents.policy_log``: one row per validation) beside a policy file."""


@cli_entry
def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--family", required=True, help="family name or family TOML")
    parser.add_argument("--steps", type=cli_int, default=300_000, help="env-steps (slots x copies) to train "
                        "(make mappo-policies' MAPPO_STEPS)")
    parser.add_argument("--seed", type=cli_int, default=0)
    parser.add_argument("--num-envs", type=cli_int, default=32)
    parser.add_argument("--first-instance", type=cli_int, default=TRAINING_FIRST,
                        help=f"first training instance (>= {TRAINING_FIRST}: the lower ones are the test and "
                        "validation sets)")
    parser.add_argument("--epochs", type=cli_int, default=RECIPE["epochs"])
    parser.add_argument("--minibatch", type=cli_int, default=RECIPE["minibatch"], help="minibatch, in env-steps")
    parser.add_argument("--lr", type=float, default=RECIPE["lr"])
    parser.add_argument("--threads", type=cli_int, default=1)
    parser.add_argument("--out", type=Path, default=None,
                        help=f"policy file (default out/mappo/FAMILY.pt; with {WRITE_COMMITTED}, the committed "
                        "agents/checkpoints/mappo/FAMILY.pt)")
    parser.add_argument(WRITE_COMMITTED, action="store_true",
                        help="allow writing under agents/checkpoints (make mappo-policies)")
    parser.add_argument("--quiet", action="store_true", help="log only every 10th iteration and the last")
    parser.add_argument("--entropy-coeff", type=float, default=LOSS["entropy_coeff"], help="entropy bonus weight")
    parser.add_argument("--action-format", choices=("box", "multidiscrete"), default="multidiscrete",
                        help="independent categoricals over the multidiscrete action, or a TanhNormal over the box one")
    parser.add_argument("--mask-votes", action=argparse.BooleanOptionalAction, default=None,
                        help="no vote for a GT whose demand is met (multidiscrete only; its default)")
    parser.add_argument("--value-norm", action=argparse.BooleanOptionalAction, default=True,
                        help="normalise the value targets (running mean/std, ValueNorm)")
    parser.add_argument("--constraint", choices=CONSTRAINT_CHOICES, default="paced",
                        help="paced: MAPPO-Lagrangian, the in-house paced per-GT multipliers in the observation and "
                        "the reward; none: the demand-share bonus alone (the recipe before issue 35)")
    parser.add_argument("--validate-every", type=cli_int, default=Validation.every,
                        help="C2-first validation on validation instances 100.. every this many iterations (0: never)")
    parser.add_argument("--patience", type=cli_int, default=Validation.patience,
                        help="stop after this many validations without a better score (0: train to --steps); the "
                        "exported policy is the best validated one")
    args = parser.parse_args(argv)
    _check_args(args)
    name = load_family(args.family).spec.name           # a bad name or TOML is refused here, in one line
    if args.out is None and args.write_committed and args.family not in family_names():
        raise InputError(PROG, "--family", f"{args.family}: committed policies are for the shipped families only "
                         f"({', '.join(family_names())}); give --out")
    out = args.out or (policy_path(name) if args.write_committed else DEFAULT_OUT / f"{name}.pt")
    check_output(out, PROG, "--out", args.write_committed, siblings=SIBLINGS)
    if args.mask_votes and args.action_format != "multidiscrete":
        raise InputError(PROG, "--mask-votes", "needs --action-format multidiscrete")
    mask = args.action_format == "multidiscrete" if args.mask_votes is None else args.mask_votes
    paced = args.constraint == "paced"
    cfg = MappoConfig(action_format=args.action_format, mask_votes=mask, constraint=args.constraint,
                      demand_bonus=0.0 if paced else MappoConfig.demand_bonus, **(PACED_DUAL if paced else {}))
    from sagin_bench.env.torchrl_env import SaginTorchRLEnv

    SaginTorchRLEnv.check_memory(load_scenario(args.family, args.first_instance), args.num_envs, cfg.env_kwargs(),
                                "--num-envs")
    torch.set_num_threads(args.threads)
    lines: list[str] = []

    def log(line: str) -> None:
        lines.append(line)
        if not args.quiet or len(lines) % 10 == 0:
            print(line, flush=True)

    result = train(args.family, args.steps, args.seed, args.num_envs, args.first_instance, args.epochs,
                   args.minibatch, args.lr, cfg, log, args.entropy_coeff, args.value_norm,
                   Validation(args.validate_every, args.patience))
    if args.quiet:
        print(lines[-1], flush=True)
    last = result.last
    iterations = last["iteration"]
    record = policy_record(result.actor, result.env, cfg)
    provenance = {"family": name, "algorithm": "TorchRL ClipPPOLoss (MAPPO, centralised critic)",
                  "commit": git_commit(), "budget_env_steps": last["env_steps"], "seed": args.seed,
                  "num_envs": args.num_envs, "loss": {**LOSS, "entropy_coeff": args.entropy_coeff},
                  "value_norm": args.value_norm,
                  "gae": GAE, "epochs": args.epochs, "minibatch": args.minibatch, "lr": args.lr,
                  "training_instances": [args.first_instance, args.first_instance + iterations - 1],
                  "command": "python -m agents.mappo_train " + " ".join(sys.argv[1:] if argv is None else argv),
                  "config": record["config"], "final": last, "validate_every": args.validate_every,
                  "patience": args.patience, "validated_iteration": result.best_iteration,
                  "stopped_early": result.stopped_early}
    out.parent.mkdir(parents=True, exist_ok=True)   # only now, after training: each file replaced whole, or kept
    if result.best_iteration:
        log_csv = compact_frame(pd.DataFrame(result.rows), result.best_iteration)
        write_text_atomic(log_csv.to_csv(index=False, float_format="%.6g"), out.with_suffix(".log.csv"))
    save_atomic(record, out)
    write_json_atomic(provenance, out.with_suffix(".json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
