"""The console script imports only the subcommand it runs, and still lists every command for ``--help``."""

from __future__ import annotations

import subprocess
import sys

import pytest

from ramvsnet.cli import COMMAND_MODULES, build_parser, requested_command


@pytest.mark.parametrize(("argv", "expected"), [
    (["fuse", "run"], "fuse"),
    (["-v", "fuse", "run"], "fuse"),
    (["-vv", "-q", "import", "colmap"], "import"),
    (["--help"], None),
    (["-h", "fuse"], None),
    ([], None),
    (["bogus", "fuse"], None),
])
def test_requested_command(argv: list[str], expected: str | None) -> None:
    assert requested_command(argv) == expected


def test_only_registers_one_command() -> None:
    parser = build_parser(only="fuse")
    args = parser.parse_args(["fuse", "somewhere"])
    assert args.command == "fuse"
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--data", "x", "--out", "y"])


def test_full_parser_lists_every_command() -> None:
    help_text = build_parser().format_help()
    for name in COMMAND_MODULES:
        assert name in help_text


def test_fuse_help_does_not_import_torch_or_training() -> None:
    code = ("import sys\nfrom ramvsnet.cli import main\n"
            "try:\n    main(['fuse', '--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('torch', 'ramvsnet.training', 'ramvsnet.synth') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
