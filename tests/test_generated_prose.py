"""The generated pages read as prose: no sentence over ``MAX_SENTENCE_WORDS`` words (verdicts are tables), and no
line of a family page repeats a phrase per instance. Tables, headings, images and comments are not prose."""

import re
from pathlib import Path

from sagin_bench.scenario import family_names

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "results"
MAX_SENTENCE_WORDS = 60
PAGES = ("index.md", "timing.md", "findings.md", "marl.md", "scaling.md", *(f"{f}.md" for f in family_names()))
"""The generated pages checked (``python -m sagin_bench.report``, ``sagin_bench.findings``, ``agents.experiment
report``, ``sagin_bench.scaling_report``)."""


def sentences(markdown: str) -> list[str]:
    """The prose sentences of ``markdown``: comments, code blocks, tables, headings and images left out, each
    remaining line split after ``.``, ``!`` or ``?`` followed by white space."""
    text = re.sub(r"<!--.*?-->|```.*?```", "", markdown, flags=re.S)
    prose = [line.strip() for line in text.splitlines()
             if line.strip() and not line.lstrip().startswith(("|", "#", "!["))]
    return [s for line in prose for s in re.split(r"(?<=[.!?])\s+", line) if s]


def test_sentences_splits_prose_only() -> None:
    text = "<!-- a b c -->\n# Head\n\nOne two. Three 1.5 four? Five\n| a | b. c |\n![x](y.png)\n"
    assert sentences(text) == ["One two.", "Three 1.5 four?", "Five"]


def test_no_generated_sentence_is_over_the_limit() -> None:
    for page in PAGES:
        for sentence in sentences((DOCS / page).read_text(encoding="utf-8")):
            assert len(sentence.split()) <= MAX_SENTENCE_WORDS, f"{page}: {sentence[:120]}"


def test_no_family_page_line_repeats_a_phrase_per_instance() -> None:
    for family in family_names():
        text = (DOCS / f"{family}.md").read_text(encoding="utf-8")
        for line in text.splitlines():
            if not line.startswith("|"):
                assert len(re.findall(r"\binstance \d+\b", line)) <= 2, f"{family}.md: {line[:120]}"
