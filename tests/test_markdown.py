"""The one markdown table helper: a header, a rule, a row per entry, and no row of another width."""

import pytest

from sagin_bench.markdown import table


def test_a_table_is_a_header_a_rule_and_its_rows() -> None:
    assert table(["a", "b"], [[1, "x"], ["–", 2.5]]) == "| a | b |\n|---|---|\n| 1 | x |\n| – | 2.5 |"
    assert table(["a"], []) == "| a |\n|---|"


def test_a_row_of_another_width_is_refused() -> None:
    with pytest.raises(ValueError, match="a row of 1 cells under a header of 2"):
        table(["a", "b"], [["only one"]])
