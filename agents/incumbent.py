"""A retrained policy replaces the committed one only where it validates better (``make retrain``).

The candidate (the run's export) and the incumbent (the policy committed before) are scored C2 first
(``agents.validation``: one greedy and one drawn episode per instance, ``c2_first_key``) on ``CHOICE_INSTANCES``,
validation instances that the run's own choice of its best checkpoint (100-104) never played. The better one is
the committed ``FAMILY__METHOD.pt``; a tie keeps the incumbent. Each choice is a row of ``CHOICES_FILE``
(``CHOICE_COLUMNS``), so the recipe behind every committed policy is chosen on validation and said.

    python -m agents.incumbent --family F --method M|mappo --incumbent OLD.pt --candidate NEW.pt
        [--write-committed]

Without ``--write-committed`` it prints the choice and changes nothing; with it, the policy that lost is copied to
``rejected/`` beside ``--incumbent`` before the winner is installed.
"""

from __future__ import annotations

import fcntl
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from sagin_bench.errors import ArgumentParser, InputError, cli_entry
from sagin_bench.scenario import family_names, load_scenario

from .checkpoint import COMMITTED_DIR, load, policy_from_record, write_text_atomic
from .mappo import POLICY_FORMAT as MAPPO_FORMAT
from .mappo import actor_play, load_actor, policy_config
from .mappo import policy_path as mappo_policy_path
from .methods import METHODS
from .solver import QUICK, checkpoint_path
from .validation import COLUMNS, c2_first_key, validation_score

CHOICE_INSTANCES = tuple(range(105, 115))
"""Validation instances on which a candidate meets the incumbent (10; the run chose its checkpoint on 100-104)."""
CHOICES_FILE = COMMITTED_DIR / "choices.csv"
"""One row per (family, method): which policy is committed and both validation scores."""
CHOICE_COLUMNS = ("family", "method", "kept", "candidate_commit", "incumbent_commit",
                  *(f"{who}_{c.removeprefix('val_')}" for who in ("candidate", "incumbent") for c in COLUMNS))
MAPPO = "mappo"
"""The library MAPPO's policies meet their incumbents like the six methods' (``make mappo-policies``)."""
PROG = "python -m agents.incumbent"
SIBLINGS = (".json", ".log.csv")
"""Files that travel with a policy file (its provenance and, for a validated run, its log)."""


def score(path: Path, family: str, instances: Sequence[int] = CHOICE_INSTANCES) -> dict[str, float]:
    """``agents.validation.COLUMNS`` of the policy file ``path`` (an in-house policy or a ``mappo`` one, as the
    file's format says) on ``family``'s ``instances``."""
    record = load(path)
    if record.get("format") == MAPPO_FORMAT:
        cfg = policy_config(record, str(path))
        actor = load_actor(record, cfg.play_env(load_scenario(family, instances[0])), str(path))
        return validation_score(None, family, instances, None, play=actor_play(actor, cfg))
    policy = policy_from_record(record, str(path))
    return validation_score(policy, family, instances, QUICK.env_options(record=True))


def committed_path(family: str, method: str) -> Path:
    """Where the committed policy of ``method`` (an in-house method or ``mappo``) for ``family`` lies."""
    return mappo_policy_path(family) if method == MAPPO else checkpoint_path(family, method)


def _commit(path: Path) -> str:
    """The commit a policy was trained at, from its provenance (``git_commit``; a ``mappo`` file's ``commit``)."""
    provenance = path.with_suffix(".json")
    if not provenance.is_file():
        return "unknown"
    fields = pd.read_json(provenance, typ="series")
    return str(fields.get("git_commit", fields.get("commit", "unknown")))


def choose(family: str, method: str, incumbent: Path, candidate: Path,
           instances: Sequence[int] = CHOICE_INSTANCES) -> dict[str, object]:
    """The ``CHOICE_COLUMNS`` row of the meeting on ``instances``: ``kept`` is ``candidate`` when its
    ``c2_first_key`` is smaller."""
    new, old = score(candidate, family, instances), score(incumbent, family, instances)
    row: dict[str, object] = {"family": family, "method": method,
                              "kept": "candidate" if c2_first_key(new) < c2_first_key(old) else "incumbent",
                              "candidate_commit": _commit(candidate), "incumbent_commit": _commit(incumbent)}
    for who, s in (("candidate", new), ("incumbent", old)):
        row.update({f"{who}_{c.removeprefix('val_')}": s[c] for c in COLUMNS})
    return row


def record_choice(row: dict[str, object], path: Path = CHOICES_FILE) -> None:
    """Add ``row`` to the choices file, replacing an older row of its (family, method); written atomically under
    a lock (``.choices.csv.lock`` beside it), so rows that another retraining writes meanwhile stay."""
    with open(path.parent / f".{path.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        rows = pd.read_csv(path) if path.is_file() else pd.DataFrame(columns=list(CHOICE_COLUMNS))
        rows = rows[(rows["family"] != row["family"]) | (rows["method"] != row["method"])]
        rows = pd.concat([rows, pd.DataFrame([row])], ignore_index=True).sort_values(["family", "method"])
        write_text_atomic(rows[list(CHOICE_COLUMNS)].to_csv(index=False, float_format="%.6g"), path)


def install(source: Path, target: Path) -> None:
    """Copy the policy file ``source`` (``.pt``) and its siblings over ``target``'s (a sibling ``source`` lacks
    is removed)."""
    for suffix in (".pt", *SIBLINGS):
        src, dst = source.with_suffix(suffix), target.with_suffix(suffix)
        if src.is_file():
            shutil.copyfile(src, dst)
        else:
            dst.unlink(missing_ok=True)


@cli_entry
def main(argv: Sequence[str] | None = None) -> int:
    p = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--family", required=True, choices=family_names())
    p.add_argument("--method", required=True, choices=[*METHODS, MAPPO])
    p.add_argument("--incumbent", type=Path, required=True, help="the policy committed before")
    p.add_argument("--candidate", type=Path, required=True, help="the retrained policy")
    p.add_argument("--write-committed", action="store_true", help="install the better one as the committed "
                   "FAMILY__METHOD.pt and record the choice in agents/checkpoints/choices.csv")
    args = p.parse_args(argv)
    for flag, path in (("--incumbent", args.incumbent), ("--candidate", args.candidate)):
        if not path.is_file():
            raise InputError(PROG, flag, f"{path} is not a file")
    row = choose(args.family, args.method, args.incumbent, args.candidate)
    print(pd.Series(row).to_string())
    if args.write_committed:
        target = committed_path(args.family, args.method)
        loser = args.incumbent if row["kept"] == "candidate" else args.candidate
        chosen = args.candidate if row["kept"] == "candidate" else args.incumbent
        kept_aside = args.incumbent.parent / "rejected" / target.name
        kept_aside.parent.mkdir(parents=True, exist_ok=True)
        install(loser, kept_aside)                 # the policy that lost stays readable beside the incumbent's copy
        if chosen.resolve() != target.resolve():
            install(chosen, target)
        record_choice(row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
