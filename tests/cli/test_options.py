"""Options shared by several commands are spelled and explained the same everywhere."""

from __future__ import annotations

import pytest

from ramvsnet.cli import build_parser


@pytest.mark.parametrize("command", [["train", "--data", "d", "--out", "o"], ["synth", "out"],
                                     ["record", "run", "--out", "r.rrd"], ["eval", "run"],
                                     ["import", "colmap", "m", "--images", "i", "--out", "o"],
                                     ["infer", "scene", "--out", "o"], ["fuse", "run"], ["mesh", "run"]])
@pytest.mark.parametrize("flag", ["--quiet", "--no-progress"])
def test_one_progress_flag_everywhere(command, flag):
    if flag == "--no-progress" and command[0] in ("infer", "fuse", "mesh", "record", "eval"):
        pytest.skip("the earlier name existed only in train, synth and import")
    args = build_parser().parse_args([*command, flag])
    assert args.quiet is True
    assert build_parser().parse_args(command).quiet is False


def test_device_help_is_the_same_in_infer_and_train():
    parser = build_parser()
    helps = {}
    for action in parser._subparsers._group_actions[0].choices.items():
        name, sub = action
        for option in sub._actions:
            if "--device" in option.option_strings:
                helps[name] = option.help
    assert helps["infer"].startswith("auto (CUDA when available, else cpu), cpu, cuda, cuda:N")
    assert helps["train"].startswith("auto (CUDA when available, else cpu), cpu, cuda, cuda:N")
    assert helps["infer"].endswith("checked before any work (default: auto)") and helps["train"].endswith(
        "checked before any work (default: auto)")


def test_infer_help_states_the_bundled_theta():
    from ramvsnet.cli.infer_command import _bundled_theta_note
    from ramvsnet.inference.bundled import bundled_weights
    from ramvsnet.models.weights import read_config

    theta = read_config(bundled_weights("ramvsnet")).theta
    assert _bundled_theta_note() == f"; the bundled RA-MVSNet weights': {theta:g}"
