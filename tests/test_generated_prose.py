"""The pages read as prose: no sentence over ``MAX_SENTENCE_WORDS`` words on a generated page (verdicts are tables)
or a hand-written one (README.md, docs/*.md), and no line of a family page repeats a phrase per instance. Tables,
headings, images, code and comments are not prose."""

import re
from pathlib import Path

from sagin_bench.scenario import family_names
from tests.test_docs_length import HAND_WRITTEN

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "results"
MAX_SENTENCE_WORDS = 60
PAGES = ("index.md", "timing.md", "findings.md", "marl.md", "scaling.md", *(f"{f}.md" for f in family_names()))
"""The generated pages checked (``python -m sagin_bench.report``, ``sagin_bench.findings``, ``agents.experiment
report``, ``sagin_bench.scaling_report``)."""


def sentences(markdown: str) -> list[str]:
    """The prose sentences of ``markdown``: comments, code blocks, tables, headings and images left out, the lines
    of a paragraph or list item joined, each split after ``.``, ``!`` or ``?`` followed by white space."""
    text = re.sub(r"<!--.*?-->|```.*?```", "", markdown, flags=re.S)
    paragraphs: list[list[str]] = []
    for line in (raw.strip() for raw in text.splitlines()):
        starts = not line or line.startswith(("|", "#", "![")) or re.match(r"([-*+]|\d+\.)\s", line)
        if starts or not paragraphs:
            paragraphs.append([])
        if line and not line.startswith(("|", "#", "![")):
            paragraphs[-1].append(line)
    return [s for p in paragraphs if p for s in re.split(r"(?<=[.!?])\s+", " ".join(p)) if s]


def test_sentences_splits_prose_only() -> None:
    text = "<!-- a b c -->\n# Head\n\nOne two. Three 1.5 four? Five\n| a | b. c |\n![x](y.png)\n"
    assert sentences(text) == ["One two.", "Three 1.5 four?", "Five"]
    wrapped = "A long\nsentence wraps. Then\n- an item\n  goes on.\n\n```\ncode. here\n```\nLast."
    assert sentences(wrapped) == ["A long sentence wraps.", "Then", "- an item goes on.", "Last."]


def test_no_generated_sentence_is_over_the_limit() -> None:
    for page in PAGES:
        for sentence in sentences((DOCS / page).read_text(encoding="utf-8")):
            assert len(sentence.split()) <= MAX_SENTENCE_WORDS, f"{page}: {sentence[:120]}"


def test_no_hand_written_sentence_is_over_the_limit() -> None:
    long = [f"{p.relative_to(ROOT).as_posix()}: {s[:80]}" for p in HAND_WRITTEN
            for s in sentences(p.read_text(encoding="utf-8")) if len(s.split()) > MAX_SENTENCE_WORDS]
    assert not long, f"{len(long)} sentences over {MAX_SENTENCE_WORDS} words: {long}"


def test_no_family_page_line_repeats_a_phrase_per_instance() -> None:
    for family in family_names():
        text = (DOCS / f"{family}.md").read_text(encoding="utf-8")
        for line in text.splitlines():
            if not line.startswith("|"):
                assert len(re.findall(r"\binstance \d+\b", line)) <= 2, f"{family}.md: {line[:120]}"
