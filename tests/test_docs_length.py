"""Every hand-written page is short enough to read: at most ``MAX_PAGE_WORDS`` words (README.md and docs/*.md;
the generated pages under docs/results/ are bounded by their generators and tests/test_generated_prose.py)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAX_PAGE_WORDS = 3000
HAND_WRITTEN = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
"""The hand-written pages: the README and the docs folder's own pages (not docs/results/)."""


def words(path: Path) -> int:
    """Whitespace-separated words of a page, tables and code included (what a reader scrolls through)."""
    return len(path.read_text(encoding="utf-8").split())


def test_the_pages_are_found() -> None:
    assert len(HAND_WRITTEN) >= 8 and all(p.is_file() for p in HAND_WRITTEN)


def test_no_hand_written_page_is_over_the_limit() -> None:
    over = {p.relative_to(ROOT).as_posix(): words(p) for p in HAND_WRITTEN if words(p) > MAX_PAGE_WORDS}
    assert not over, f"hand-written pages over {MAX_PAGE_WORDS} words: {over}"


MAX_TOTAL_WORDS = 29_970
"""A ceiling on every page together (README.md and docs/**/*.md, generated pages included): today's total (29,933
after issue 37's ninth round, from 42.0k) with a little room, so the docs cannot grow back past issue 37's goal of
30,000."""


def test_the_docs_together_stay_under_the_ceiling() -> None:
    pages = (ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")))
    total = sum(words(p) for p in pages)
    assert len(pages) > len(HAND_WRITTEN) and total <= MAX_TOTAL_WORDS, f"{total} words in {len(pages)} pages"
