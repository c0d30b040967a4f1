"""The README fits two screens and its claims hold: the who-wins block agrees with the leaderboard, its links
resolve, `make demo` resumes instead of deleting, and LICENSE and CITATION.cff match pyproject.toml."""

import re
import tomllib
from pathlib import Path

import yaml

from sagin_bench.scenario import family_names

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_readme_fits_two_screens() -> None:
    assert len(README.splitlines()) <= 120
    prose = re.sub(r"```.*?```", "", README, flags=re.S)
    prose = "\n".join(line for line in prose.splitlines() if not line.startswith("|"))      # tables are not prose
    for paragraph in re.split(r"\n\s*\n", prose):
        assert len(paragraph.split()) <= 150, paragraph[:80]


def test_readme_links_resolve() -> None:
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        assert (ROOT / target).exists(), target


def _first_ranked() -> dict[str, str]:
    """family -> first-ranked solver, from the generated docs/results/index.md's leaderboard (a solver chosen on the
    validation records carries a † after its name)."""
    index = (ROOT / "docs" / "results" / "index.md").read_text()
    board = index.split("\n| family | first-ranked |")[1].split("\n\n")[0]
    return dict(re.findall(r"^\| (\w+) \| `(\w+)`†? \((?:model-based|MARL|heuristic)[^|]*\|", board, flags=re.M))


def _head_to_head() -> list[tuple[str, str, str, str, str]]:
    """(A, B, A wins, no significant difference, B wins) per pair of solver families, from the generated
    docs/results/findings.md's sentences (``Model-based against MARL: wins on 7 of 7 families, ...``)."""
    findings = (ROOT / "docs" / "results" / "findings.md").read_text()
    found = re.findall(r"(\S+) against (\S+): wins on (\d+) of \d+ families(?:, no significant difference on (\d+))?"
                       r"(?:, loses on (\d+))?", findings)
    return [(a, b, wins, ties or "0", losses or "0") for a, b, wins, ties, losses in found]


def test_who_wins_block_agrees_with_the_leaderboard() -> None:
    block = README.split("<!-- who-wins:start -->")[1].split("<!-- who-wins:end -->")[0]
    firsts = _first_ranked()
    assert sorted(firsts) == sorted(family_names())
    ranked = re.search(r"First-ranked: (.*?) of (\d+) families\.", block)
    assert ranked and int(ranked[2]) == len(firsts)
    claimed = dict(re.findall(r"`(\w+)` \([^)]+\) on (\d+)", ranked[1]))
    assert claimed == {s: str(list(firsts.values()).count(s)) for s in set(firsts.values())}
    pairs = _head_to_head()
    assert len(pairs) == 3 and all(f"{a} against {b} {wins} / {ties} / {losses}".lower() in block.lower()
                                   for a, b, wins, ties, losses in pairs)
    assert "](docs/results/findings.md)" in block and "|" not in block          # a verdict, not a copy of the table


def test_make_demo_resumes_instead_of_deleting() -> None:
    makefile = (ROOT / "Makefile").read_text()
    recipe = makefile.split("\ndemo:")[1].split("\n\n")[0]
    assert "rm " not in recipe and "prepare_regeneration(\"out/demo\"" in recipe
    assert "--scenario dense_gts --out out/demo" in recipe


def test_license_and_citation_match_pyproject() -> None:
    assert PYPROJECT["license"] == "MIT" and (ROOT / "LICENSE").read_text().startswith("MIT License")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    assert {"message", "title", "authors"} <= set(cff) and all(a.get("name") or a.get("family-names")
                                                               for a in cff["authors"])
    assert cff["version"] == PYPROJECT["version"] and cff["license"] == PYPROJECT["license"]
    assert [a["name"] for a in PYPROJECT["authors"]] == [a.get("name") for a in cff["authors"]]
    assert set(PYPROJECT["keywords"]) == set(cff["keywords"]) and PYPROJECT["classifiers"]
    allowed = {"abstract", "authors", "cff-version", "commit", "contact", "date-released", "doi", "identifiers",
               "keywords", "license", "license-url", "message", "preferred-citation", "references", "repository",
               "repository-artifact", "repository-code", "title", "type", "url", "version"}
    assert set(cff) <= allowed and cff["type"] in ("software", "dataset")
