"""Library messages go through logging; the command line prints them one line each, as -v / -q ask."""

from __future__ import annotations

import logging

import pytest

from ramvsnet.cli import build_parser, main
from ramvsnet.cli.messages import configure_messages


@pytest.fixture(autouse=True)
def _restore_loggers():
    yield
    configure_messages(0)


@pytest.mark.parametrize(("verbosity", "shown"), [(-1, set()), (0, {"warning: careful"}),
                                                  (1, {"warning: careful", "loaded"}),
                                                  (2, {"warning: careful", "loaded", "debug: detail"})])
def test_levels(verbosity, shown, capsys):
    configure_messages(verbosity)
    log = logging.getLogger("ramvsnet.pipeline.infer_step")
    log.debug("detail")
    log.info("loaded")
    log.warning("careful")
    lines = set(capsys.readouterr().err.splitlines())
    assert lines == shown


def test_configuring_twice_prints_once(capsys):
    configure_messages(0)
    configure_messages(0)
    logging.getLogger("workbench.viewer").warning("once")
    assert capsys.readouterr().err == "warning: once\n"


def test_global_flags_parse():
    args = build_parser().parse_args(["-vv", "fuse", "run"])
    assert args.verbose == 2 and not args.quiet_messages
    assert build_parser().parse_args(["-q", "fuse", "run"]).quiet_messages


def test_verbose_infer_says_which_weights_and_planes(plane_scene, tmp_path, capsys):
    assert main(["-v", "infer", str(plane_scene), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "views of" in err and "planes per stage" in err
    assert main(["-q", "infer", str(plane_scene), "--out", str(tmp_path / "run2")]) == 0
    assert capsys.readouterr().err == ""
