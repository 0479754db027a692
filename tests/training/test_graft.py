"""Grafting re-fitted tensors into the weights they came from (ramvsnet/training/graft.py)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from ramvsnet.io.digest import sha256_of
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import load_model, read_card, read_tensors, save_weights
from ramvsnet.training import graft

TINY = dict(num_hypotheses=(8, 4, 4))
HEAD = "distance_heads.2"


def _base(path: Path, config: ModelConfig | None = None) -> Path:
    torch.manual_seed(0)
    return save_weights(CascadeMVSNet(config or ModelConfig.ramvsnet(**TINY)), path,
                        {"soup": {"ingredients": []}, "trained_relative_spacing": {"epipolar_px_median": 2.0}})


def _refit(base: Path, path: Path, touch: tuple[str, ...] = (HEAD,), started: str | None = None,
           config: ModelConfig | None = None) -> Path:
    """``base``'s model with every tensor under ``touch`` moved, as a re-fit's export with its card."""
    model = load_model(base)
    if config is not None:
        state = model.state_dict()
        model = CascadeMVSNet(config)
        model.load_state_dict(state)
    with torch.no_grad():
        for name, t in model.state_dict().items():
            if graft.matches_prefix(name, touch) and t.is_floating_point():
                t.add_(0.5)
    card = {"seed": 5, "wall_s": 123.0, "initialised_from": {"path": str(base), "sha256": started or sha256_of(base)}}
    return save_weights(model, path, card)


def test_the_graft_takes_the_prefixed_tensors_and_keeps_the_rest_and_the_card(tmp_path: Path) -> None:
    base = _base(tmp_path / "base.safetensors")
    refit = _refit(base, tmp_path / "run" / "model.safetensors")
    out = tmp_path / "out" / "grafted.safetensors"
    assert graft.main([str(base), "--from", str(refit), "--prefix", HEAD, "--write", str(out)]) == 0
    got, before, after = read_tensors(out), read_tensors(base), read_tensors(refit)
    taken = [n for n in got if n.startswith(HEAD + ".")]
    assert taken and all(torch.equal(got[n], after[n]) and not torch.equal(got[n], before[n]) for n in taken)
    assert all(torch.equal(got[n], before[n]) for n in got if n not in taken)
    card = read_card(out)
    assert card["soup"] == {"ingredients": []} and card["trained_relative_spacing"]["epipolar_px_median"] == 2.0
    assert card["graft"]["prefixes"] == [HEAD] and card["graft"]["tensors"] == sorted(taken)
    assert card["graft"]["parameters"] == sum(got[n].numel() for n in taken)
    assert card["graft"]["from"]["card"]["wall_s"] == 123.0 and card["graft"]["from"]["sha256"] == sha256_of(refit)
    assert json.loads(out.with_suffix(".json").read_text()) == card
    load_model(out)


def test_the_graft_may_overwrite_its_base(tmp_path: Path) -> None:
    base = _base(tmp_path / "base.safetensors")
    refit = _refit(base, tmp_path / "model.safetensors")
    assert graft.main([str(base), "--from", str(refit), "--prefix", HEAD, "--write", str(base)]) == 0
    assert torch.equal(read_tensors(base)[f"{HEAD}.conv.weight"], read_tensors(refit)[f"{HEAD}.conv.weight"])


def test_the_base_config_and_its_inference_settings_are_kept(tmp_path: Path) -> None:
    base_config = replace(ModelConfig.ramvsnet(**TINY), theta=0.3, fusion_stages="last")
    base = _base(tmp_path / "base.safetensors", base_config)
    refit = _refit(base, tmp_path / "model.safetensors", config=replace(base_config, theta=0.1, fusion_stages="all"))
    out = graft.write_graft(base, refit, [HEAD], tmp_path / "out.safetensors")
    model = load_model(out)
    assert (model.config.theta, model.config.fusion_stages) == (0.3, "last")


def test_prefixes_match_at_a_dot() -> None:
    assert graft.matches_prefix("distance_heads.2.conv.weight", ["distance_heads.2"])
    assert graft.matches_prefix("distance_heads.2.conv.weight", ["distance_heads.2."])
    assert not graft.matches_prefix("distance_heads.20.conv.weight", ["distance_heads.2"])
    assert not graft.matches_prefix("regularizations.2.up0.weight", ["distance_heads"])


def test_a_graft_onto_a_grafted_file_keeps_the_earlier_record(tmp_path: Path) -> None:
    base = _base(tmp_path / "base.safetensors")
    first = graft.write_graft(base, _refit(base, tmp_path / "r1.safetensors"), [HEAD], tmp_path / "g1.safetensors")
    second = graft.write_graft(first, _refit(first, tmp_path / "r2.safetensors"), [HEAD], tmp_path / "g2.safetensors")
    card = read_card(second)
    assert card["graft"]["from"]["path"].endswith("r2.safetensors")
    assert card["graft"]["previous"]["from"]["path"].endswith("r1.safetensors")


@pytest.mark.parametrize("case", ["trained_more", "other_base", "other_model", "unknown_prefix", "diverged"])
def test_a_refit_that_does_not_qualify_is_refused_with_one_line(tmp_path: Path, case: str,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    base = _base(tmp_path / "base.safetensors")
    run = tmp_path / "model.safetensors"
    prefix = HEAD
    if case == "trained_more":
        refit, field = _refit(base, run, touch=(HEAD, "regularizations.2")), "regularizations.2."
    elif case == "other_base":
        refit, field = _refit(base, run, started="0" * 64), "initialised_from.sha256"
    elif case == "other_model":
        torch.manual_seed(1)
        refit = save_weights(CascadeMVSNet(ModelConfig.casmvsnet(**TINY)), run, {})
        field = "config."
    elif case == "diverged":
        refit = _refit(base, run)
        tensors = read_tensors(refit)
        tensors[f"{HEAD}.conv.bias"][0] = float("nan")
        model = CascadeMVSNet(ModelConfig.ramvsnet(**TINY))
        model.load_state_dict(tensors)
        refit, field = save_weights(model, run, read_card(refit)), "NaN"
    else:
        refit, field, prefix = _refit(base, run), "--prefix", "no_such_module"
    out = tmp_path / "out.safetensors"
    assert graft.main([str(base), "--from", str(refit), "--prefix", prefix, "--write", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("graft: error:") and field in err[0]
    assert not out.exists() and not out.with_suffix(".json").exists()
