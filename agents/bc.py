"""``python -m agents.bc``: behaviour cloning of the oracle into a decentralised policy (DAgger-style).

    python -m agents.bc --family paper --plans out/bc --instances 1000-1059 --episodes 300 --export FILE.pt
        [--num-envs 8] [--lr 3e-3] [--learner-share 0.5] [--seed 0]

The policy is the committed recipe's (``agents.solver.QUICK``: ``neurcomm``, H = 32, paced multipliers, extended
observation, GT-scored heads). Each episode plays one training instance's oracle plan (``agents.expert``: cached in
``PLANS/FAMILY/plans``, solved by ``sca_oracle`` where absent) in B copies. In every slot each UAV's policy reads its
own observation and its M21 neighbours' messages, exactly as when it plays; its label is the ``TrackingExpert``'s
action at the state it is in. The action executed is the expert's, or with probability ``learner_share`` (rising
linearly from 0 over the run) the policy's own draw, so the policy also sees, and is labelled in, the states its own
errors lead to (DAgger). The loss is the cross-entropy of each categorical head (hor, ver, ma, vote, slot), summed
over heads and averaged over UAVs and copies; a vote label the policy's mask forbids (a met GT) is left out. BPTT is
truncated every ``QUICK.rollout`` slots. Only the labels come from the centralised plan; execution stays
decentralised.

``--export`` writes the policy file (``checkpoint.policy_record``) that ``python -m agents.train --init-policy``
fine-tunes, and a ``.json`` beside it with the command, the per-episode losses and the plans' CPU seconds.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F

from sagin_bench.env import BatchedEnv
from sagin_bench.errors import ArgumentParser, InputError, cli_entry, cli_int
from sagin_bench.plan import Plan
from sagin_bench.run import git_commit, parse_range
from sagin_bench.scenario import Scenario

from .a2c import optimiser
from .checkpoint import WRITE_COMMITTED, check_output, policy_record, save_atomic, write_json_atomic
from .expert import OraclePlans, TrackingExpert
from .heads import MASKED_LOGIT, HeadOutput, SampledAction
from .methods import Carry, Method
from .retrain import FAMILY_CONFIG
from .rollout import start_playing
from .solver import QUICK
from .train import TrainConfig, build_policy


@dataclass(frozen=True)
class CloneConfig:
    """The cloning run's settings (the policy's own are ``TrainConfig``'s)."""

    episodes: int = 300
    """Episodes (one optimiser step per ``bptt`` slots of each)."""
    num_envs: int = 8
    """Copies B of each instance (they differ once the learner's own draws are mixed in)."""
    lr: float = 3e-3
    """Adam learning rate of every weight."""
    learner_share: float = 0.5
    """Probability that a UAV executes its own draw instead of the expert's action, at the last episode (rising
    linearly from 0 at the first)."""
    bptt: int = 20
    """Slots per truncated-BPTT segment (``QUICK.rollout``)."""
    grad_clip: float = 5.0
    seed: int = 0


def imitation_loss(out: HeadOutput, labels: torch.Tensor) -> torch.Tensor:
    """Summed over the five categorical heads, the mean cross-entropy of ``labels [5, J, B]`` under ``out``'s
    logits ``[J, B, n]``; vote labels whose logit is masked (``MASKED_LOGIT``) are left out."""
    total = out.logits[0].new_zeros(())
    for head, logits in enumerate(out.logits):
        ce = F.cross_entropy(logits.flatten(0, 1), labels[head].flatten(), reduction="none")
        if head == 3:
            allowed = logits.gather(-1, labels[head].unsqueeze(-1)).flatten() > MASKED_LOGIT / 2
            total = total + (ce * allowed).sum() / allowed.sum().clamp_min(1)
        else:
            total = total + ce.mean()
    return total


def clone_episode(policy: Method, env: BatchedEnv, expert: TrackingExpert, optim: torch.optim.Optimizer,
                  learner_share: float, cfg: CloneConfig, generator: torch.Generator,
                  train: bool = True) -> float:
    """Play one episode of ``env``'s B copies under the DAgger mixture, labelling every visited state with the
    expert's action; with ``train`` take one optimiser step per ``cfg.bptt`` slots. Returns the mean imitation loss
    per slot."""
    space = policy.space
    paced, observe, obs, adj, carry = start_playing(policy, env)
    losses: list[float] = []
    segment = obs.new_zeros(())
    with torch.set_grad_enabled(train):
        while not env.done:
            out, h, c = policy.step(obs, adj, carry)
            labels = expert.indices(env)
            loss = imitation_loss(out, labels)
            segment = segment + loss
            losses.append(float(loss.detach()))
            with torch.no_grad():
                own = policy.actor.sample(out, greedy=False).indices
                mine = torch.rand(labels.shape[1:], generator=generator) < learner_share
                empty = obs.new_zeros(*labels.shape[1:], 0)
                executed = SampledAction(torch.where(mine, own, labels), empty, empty)
            result = env.step(executed.to_env(space))
            if paced is not None:
                paced.after_slot(env.slot_index, env.bits_per_gt)
            carry = Carry(h, c, out.fingerprint(), executed.onehot(space))
            obs, adj = observe(result.obs), result.adjacency
            if train and (env.slot_index % cfg.bptt == 0 or env.done):
                optim.zero_grad()
                segment.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
                optim.step()
                segment = obs.new_zeros(())
                carry = Carry(**{f.name: getattr(carry, f.name).detach() for f in dataclasses.fields(carry)})
    return sum(losses) / len(losses)


def policy_config(family: str) -> TrainConfig:
    """The committed recipe's configuration on ``family`` (``QUICK`` with the family's ``FAMILY_CONFIG``)."""
    return dataclasses.replace(QUICK, scenario=family, **FAMILY_CONFIG.get(family, {}))


def clone(examples: Sequence[tuple[Scenario, Plan]], train_cfg: TrainConfig, cfg: CloneConfig,
          policy: Method | None = None) -> tuple[Method, list[float]]:
    """Clone the plans of ``examples`` (instance, its oracle plan; episode e plays ``examples[e % len]``) into
    ``policy`` (default: a new policy of ``train_cfg``'s recipe, seeded ``cfg.seed``). Returns the policy and each
    episode's mean imitation loss per slot."""
    if not examples or cfg.episodes < 1:
        raise ValueError("clone needs at least one example and one episode")
    torch.manual_seed(cfg.seed)
    generator = torch.Generator().manual_seed(cfg.seed)
    losses: list[float] = []
    for episode in range(cfg.episodes):
        scenario, plan = examples[episode % len(examples)]
        env = BatchedEnv(scenario, cfg.num_envs, train_cfg.env_options(record=False))
        if policy is None:
            policy = build_policy(train_cfg, env)
        if episode == 0:
            optim = optimiser(policy, cfg.lr, cfg.lr)
        share = cfg.learner_share * episode / max(cfg.episodes - 1, 1)
        losses.append(clone_episode(policy, env, TrackingExpert(plan, policy.space), optim, share, cfg, generator))
    return policy, losses


PROG = "python -m agents.bc"


@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    p = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--family", required=True)
    p.add_argument("--plans", type=Path, default=Path("out/bc"), help="the oracle plans' cache folder")
    p.add_argument("--instances", default="1000-1059", help="training instances (>= 1000), e.g. 1000-1059")
    p.add_argument("--budget", default="smoke", choices=("smoke", "quick"), help="sca_oracle's budget")
    p.add_argument("--export", type=Path, required=True, help="the cloned policy file (.pt; .json beside it)")
    p.add_argument(WRITE_COMMITTED, action="store_true", help="allow --export under agents/checkpoints")
    for f in dataclasses.fields(CloneConfig):
        kind = cli_int if isinstance(f.default, int) else float
        p.add_argument("--" + f.name.replace("_", "-"), type=kind, default=f.default)
    args = p.parse_args(argv)
    check_output(args.export, PROG, "--export", args.write_committed, siblings=(".json",))
    cfg = CloneConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(CloneConfig)})
    if cfg.episodes < 1 or cfg.num_envs < 1 or cfg.bptt < 1 or not 0.0 <= cfg.learner_share <= 1.0:
        raise InputError(PROG, "--episodes/--num-envs/--bptt/--learner-share", "must be >= 1, >= 1, >= 1, in [0, 1]")
    instances = parse_range(args.instances, "--instances")
    plans = OraclePlans(args.plans, args.family, budget=args.budget)
    began = time.process_time()
    policy, losses = clone([plans.get(i) for i in instances], policy_config(args.family), cfg)
    meta = {"family": args.family, "instance": instances[0], "train_instances": "fresh", "ris_mode":
            policy_config(args.family).ris_mode, "seed": cfg.seed, "cloned_from": f"sca_oracle ({args.budget})"}
    save_atomic(policy_record(policy, meta), args.export)
    command = f"{PROG} " + shlex.join(sys.argv[1:] if argv is None else list(argv))
    write_json_atomic({"command": command, "git_commit": git_commit(), "config": dataclasses.asdict(cfg),
                       "instances": [instances[0], instances[-1]], "losses": losses,
                       "cpu_s": round(time.process_time() - began, 1),
                       "plan_cpu_s": {str(k): round(v, 2) for k, v in plans.cpu_s.items()}},
                      args.export.with_suffix(".json"))
    print(json.dumps({"episodes": len(losses), "first_loss": losses[0], "last_loss": losses[-1]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
