from pathlib import Path

import pytest

from ramvsnet.errors import InputError
from ramvsnet.io.pair_file import read_pair_file, write_pair_file


def test_round_trip_keeps_order_and_scores(tmp_path: Path) -> None:
    pairs = {3: [(0, 2346.41), (7, 0.125)], 0: [(3, 1e-7)], 7: [], 5: [(7, 12.0), (0, 3.5), (3, 1.0)]}
    path = tmp_path / "pair.txt"
    write_pair_file(path, pairs)
    back = read_pair_file(path)
    assert back == pairs and list(back) == [3, 0, 7, 5]
    assert [s for s, _ in back[5]] == [7, 0, 3]


def test_reads_mvsnet_layout_with_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "pair.txt"
    path.write_text("2\n\n0\n1 1 100.5\n1\n1 0 100.5\n\n")
    assert read_pair_file(path) == {0: [(1, 100.5)], 1: [(0, 100.5)]}


@pytest.mark.parametrize(("text", "line"), [
    ("", 1),
    ("x\n0\n0\n", 1),
    ("3\n0\n1 1 1.0\n1\n1 0 1.0\n", 1),           # says 3 views, lists 2
    ("2\n0\n2 1 1.0\n1\n1 0 1.0\n", 3),           # count mismatch
    ("2\n0\n1 1 1.0 5\n1\n1 0 1.0\n", 3),         # odd token count
    ("2\n0\n1 1 abc\n1\n1 0 1.0\n", 3),           # score not a number
    ("2\n0\n1 1 nan\n1\n1 0 1.0\n", 3),           # non-finite score
    ("2\n0\n1 1.5 1.0\n1\n1 0 1.0\n", 3),         # non-integer id
    ("2\n0\n1 1 1.0\n0\n1 1 1.0\n", 4),           # duplicate view
    ("2\n0\n1 9 1.0\n1\n1 0 1.0\n", 3),           # source not a view
    ("2\n0\n1 0 1.0\n1\n1 0 1.0\n", 3),           # view lists itself
    ("2\n0\n1 1 1.0\n1\n1 0 1.0\n\n\n2\n", 8),    # view id without source line
    ("2\n0 1\n1 1 1.0\n1\n1 0 1.0\n", 2),         # two tokens on a view line
    ("3\n0\n2 1 1.0 1 0.5\n1\n1 0 1.0\n2\n1 0 1.0\n", 3),  # source listed twice for one view
])
def test_malformed_pair_files_give_line_numbers(tmp_path: Path, text: str, line: int) -> None:
    path = tmp_path / "pair.txt"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_pair_file(path)
    assert info.value.source == str(path)
    assert info.value.field == f"line {line}"


def test_missing_pair_file(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        read_pair_file(tmp_path / "pair.txt")


def test_utf8_bom_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "pair.txt"
    path.write_bytes(b"\xef\xbb\xbf2\n0\n1 1 100.5\n1\n1 0 100.5\n")
    assert read_pair_file(path) == {0: [(1, 100.5)], 1: [(0, 100.5)]}
