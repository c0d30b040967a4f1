"""Issue 35: a retrained policy replaces the committed one only where it validates better (agents.incumbent): a tie
keeps the incumbent, the choice follows the C2-first key, installing a policy carries its siblings, and the choices
file keeps one row per (family, method)."""

from __future__ import annotations

import shutil

import pandas as pd
import pytest

from agents import incumbent
from agents.solver import checkpoint_path
from agents.validation import COLUMNS, c2_first_key

pytestmark = pytest.mark.usefixtures("one_torch_thread")
ONE = (105,)


def test_a_tie_keeps_the_incumbent_and_a_meeting_follows_the_c2_first_key() -> None:
    dial, ia2c = checkpoint_path("paper", "dial"), checkpoint_path("paper", "ia2c")
    assert incumbent.choose("paper", "dial", dial, dial, ONE)["kept"] == "incumbent"
    row = incumbent.choose("paper", "dial", incumbent=dial, candidate=ia2c, instances=ONE)
    keys = {who: c2_first_key({c: row[f"{who}_{c.removeprefix('val_')}"] for c in COLUMNS})
            for who in ("candidate", "incumbent")}
    assert row["kept"] == ("candidate" if keys["candidate"] < keys["incumbent"] else "incumbent")
    assert keys["candidate"] != keys["incumbent"]          # two different policies: a real meeting
    assert row["incumbent_commit"] != "unknown"


def test_install_carries_the_siblings_and_removes_one_the_source_lacks(tmp_path) -> None:
    source, target = tmp_path / "a" / "p.pt", tmp_path / "b" / "q.pt"
    source.parent.mkdir()
    target.parent.mkdir()
    shutil.copyfile(checkpoint_path("paper", "dial"), source)
    source.with_suffix(".json").write_text('{"git_commit": "abc"}')
    target.write_bytes(b"old")
    target.with_suffix(".log.csv").write_text("episode\n1\n")
    incumbent.install(source, target)
    assert target.read_bytes() == source.read_bytes()
    assert target.with_suffix(".json").read_text() == '{"git_commit": "abc"}'
    assert not target.with_suffix(".log.csv").exists()


def test_the_choices_file_keeps_one_row_per_family_and_method(tmp_path) -> None:
    path = tmp_path / "choices.csv"
    base = dict.fromkeys(incumbent.CHOICE_COLUMNS, 0.5)
    incumbent.record_choice({**base, "family": "paper", "method": "dial", "kept": "incumbent"}, path)
    incumbent.record_choice({**base, "family": "dense_gts", "method": "ia2c", "kept": "candidate"}, path)
    incumbent.record_choice({**base, "family": "paper", "method": "dial", "kept": "candidate"}, path)
    rows = pd.read_csv(path)
    assert list(rows.columns) == list(incumbent.CHOICE_COLUMNS)
    assert sorted(zip(rows["family"], rows["kept"], strict=True)) == [("dense_gts", "candidate"),
                                                                     ("paper", "candidate")]


def test_a_mappo_policy_meets_its_incumbent_by_the_same_rule() -> None:
    path = incumbent.committed_path("paper", incumbent.MAPPO)
    assert path.parent.name == "mappo" and path.is_file()
    row = incumbent.choose("paper", incumbent.MAPPO, path, path, ONE)
    assert row["kept"] == "incumbent" and row["candidate_greedy_uj_per_bit"] == row["incumbent_greedy_uj_per_bit"]
    assert row["incumbent_commit"] not in ("unknown", "None")        # a mappo file names its commit as "commit"
    assert 0.0 <= row["candidate_stochastic_c2_feasible_fraction"] <= 1.0


def test_the_cli_installs_the_winner_and_keeps_the_loser_readable(tmp_path, monkeypatch) -> None:
    old, new, target = tmp_path / "old" / "p.pt", tmp_path / "new" / "p.pt", tmp_path / "committed" / "p.pt"
    for path, text in ((old, b"old"), (new, b"new"), (target, b"new")):
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(text)
    recorded = []
    monkeypatch.setattr(incumbent, "choose", lambda *a: {"kept": "incumbent", "family": "paper", "method": "dial"})
    monkeypatch.setattr(incumbent, "committed_path", lambda family, method: target)
    monkeypatch.setattr(incumbent, "record_choice", recorded.append)
    assert incumbent.main(["--family", "paper", "--method", "dial", "--incumbent", str(old), "--candidate", str(new),
                           "--write-committed"]) == 0
    assert target.read_bytes() == b"old" and (old.parent / "rejected" / "p.pt").read_bytes() == b"new"
    assert recorded and recorded[0]["kept"] == "incumbent"
