"""θ selection: the grid sweep on validation scenes, the choice, and the rewritten weights and card."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import read_card, read_config, save_weights
from ramvsnet.training import theta_selection
from ramvsnet.training.theta_selection import GRID, FusionChoice, choose, write_choice


def _weights(path: Path, config: ModelConfig) -> Path:
    torch.manual_seed(0)
    return save_weights(CascadeMVSNet(config), path, card={"note": "untrained"})


def test_choose_takes_the_lowest_mean_abs_rel() -> None:
    results = {c.key: {"mean": {"abs_rel": 0.5}} for c in GRID}
    results[FusionChoice("last", 0.2).key] = {"mean": {"abs_rel": 0.1}}
    assert choose(results) == FusionChoice("last", 0.2)
    assert len({c.key for c in GRID}) == len(GRID) == 2 * len(theta_selection.THETAS) - 1  # θ = 1 only once


def test_write_choice_sets_config_and_card(tmp_path: Path) -> None:
    weights = _weights(tmp_path / "in.safetensors", ModelConfig.ramvsnet(num_hypotheses=(8, 4, 4)))
    out = write_choice(weights, tmp_path / "out.safetensors", FusionChoice("last", 0.5), {"x": {"mean": {}}})
    config = read_config(out)
    assert config.theta == 0.5 and config.fusion_stages == "last" and config.num_hypotheses == (8, 4, 4)
    card = read_card(out)
    assert card["note"] == "untrained" and card["theta_selection"]["chosen"] == {"fusion_stages": "last",
                                                                                 "theta": 0.5}
    assert json.loads((tmp_path / "out.json").read_text()) == card


def test_main_end_to_end_on_tiny_scenes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(theta_selection, "SCENES", 1)
    monkeypatch.setattr(theta_selection, "VIEWS", 3)
    monkeypatch.setattr(theta_selection, "SIZES", ((64, 64),))
    monkeypatch.setattr(theta_selection, "GRID", (FusionChoice("all", 0.5), FusionChoice("all", 1.0)))
    weights = _weights(tmp_path / "w.safetensors", ModelConfig.ramvsnet(num_hypotheses=(8, 4, 4)))
    assert theta_selection.main([str(weights), "--write", str(weights)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert set(printed["validation"]) == {"all/theta=0.5", "all/theta=1"}
    assert printed["validation"]["all/theta=1"]["64x64"]["abs_rel"] > 0
    assert read_config(weights).theta == printed["chosen"]["theta"]
    baseline = _weights(tmp_path / "cas.safetensors", ModelConfig.casmvsnet(num_hypotheses=(8, 4, 4)))
    assert theta_selection.main([str(baseline)]) == 2
    assert "no distance branch" in capsys.readouterr().err
