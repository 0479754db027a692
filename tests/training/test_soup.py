"""Weight soups (ramvsnet/training/soup.py): the (weighted) mean of the tensors, the checks, the card."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import load_model, read_card, read_tensors, save_weights
from ramvsnet.training import soup

TINY = dict(num_hypotheses=(8, 4, 4))


def _weights(path: Path, seed: int, config: ModelConfig | None = None) -> Path:
    torch.manual_seed(seed)
    model = CascadeMVSNet(config or ModelConfig.ramvsnet(**TINY))
    with torch.no_grad():  # running statistics and step counters that differ between ingredients
        for name, buffer in model.named_buffers():
            if name.endswith("num_batches_tracked"):
                buffer.fill_(seed + 10)
            elif name.endswith("running_var"):
                buffer.uniform_(0.5, 2.0)
    return save_weights(model, path, {"seed": seed, "trained_relative_spacing": {"epipolar_px_median": seed / 4}})


def test_the_soup_is_the_mean_of_the_floats_and_the_first_ingredients_counters(tmp_path: Path) -> None:
    a, b, c = (_weights(tmp_path / f"{n}.safetensors", s) for n, s in (("a", 1), ("b", 2), ("c", 3)))
    out = tmp_path / "soup" / "s.safetensors"
    assert soup.main([str(out), str(a), str(b), str(c)]) == 0
    got, parts = read_tensors(out), [read_tensors(p) for p in (a, b, c)]
    for key, t in got.items():
        if t.is_floating_point():
            want = (parts[0][key].double() + parts[1][key].double() + parts[2][key].double()) / 3
            torch.testing.assert_close(t, want.float(), atol=1e-7, rtol=0)
        else:
            assert torch.equal(t, parts[0][key])
    assert any(not torch.equal(got[k], parts[0][k]) for k in got if got[k].is_floating_point())
    load_model(out)  # a weights file like any other
    card = read_card(out)
    assert [i["card"]["seed"] for i in card["soup"]["ingredients"]] == [1, 2, 3]
    assert all(len(i["sha256"]) == 64 for i in card["soup"]["ingredients"])
    assert card["command"][:3] == ["python", "-m", "ramvsnet.training.soup"]
    assert card["trained_relative_spacing"] == {"epipolar_px_median": 0.25}  # the first ingredient's: its base
    assert json.loads(out.with_suffix(".json").read_text()) == card


def test_a_soup_of_one_weights_file_twice_is_that_file(tmp_path: Path) -> None:
    a = _weights(tmp_path / "a.safetensors", 1)
    out = soup.write_soup(tmp_path / "s.safetensors", [a, a])
    for key, t in read_tensors(out).items():
        assert torch.equal(t, read_tensors(a)[key])


def test_inference_settings_may_differ_and_come_from_the_first(tmp_path: Path) -> None:
    a = _weights(tmp_path / "a.safetensors", 1, ModelConfig.ramvsnet(**TINY, theta=0.3))
    b = _weights(tmp_path / "b.safetensors", 2, ModelConfig.ramvsnet(num_hypotheses=(16, 8, 4), theta=0.1))
    out = soup.write_soup(tmp_path / "s.safetensors", [a, b])
    assert load_model(out).config == replace(ModelConfig.ramvsnet(**TINY, theta=0.3))


@pytest.mark.parametrize("other", ["casmvsnet", "one file"])
def test_what_cannot_be_souped_gets_one_line_and_nothing_is_written(tmp_path: Path, other: str,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    a = _weights(tmp_path / "a.safetensors", 1)
    out = tmp_path / "s.safetensors"
    args = [str(out), str(a)]
    if other == "casmvsnet":
        args.append(str(_weights(tmp_path / "b.safetensors", 2, ModelConfig.casmvsnet(**TINY))))
    assert soup.main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("soup: error:")
    if other == "casmvsnet":
        assert "b.safetensors" in err[0] and "config." in err[0]
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_shares_weight_the_mean_and_four_to_one_of_a_soup_is_the_soup_of_all_five(tmp_path: Path) -> None:
    parts = [_weights(tmp_path / f"{n}.safetensors", n + 1) for n in range(5)]
    four = soup.write_soup(tmp_path / "four.safetensors", parts[:4])
    assert soup.main([str(tmp_path / "grown.safetensors"), str(four), str(parts[4]), "--shares", "4,1"]) == 0
    five = soup.write_soup(tmp_path / "five.safetensors", parts)
    grown, uniform = read_tensors(tmp_path / "grown.safetensors"), read_tensors(five)
    for key, t in grown.items():
        torch.testing.assert_close(t, uniform[key], atol=1e-6, rtol=0)
    assert any(not torch.equal(t, read_tensors(four)[key]) for key, t in grown.items() if t.is_floating_point())
    card = read_card(tmp_path / "grown.safetensors")
    assert [i["share"] for i in card["soup"]["ingredients"]] == [0.8, 0.2]
    assert card["command"][-2:] == ["--shares", "4,1"] and card["soup"]["rule"].startswith("weighted")
    assert read_card(five)["soup"]["rule"].startswith("uniform")


@pytest.mark.parametrize("shares", ["1", "1,0", "1,-2", "1,x", "1,nan"])
def test_bad_shares_get_one_line_and_nothing_is_written(tmp_path: Path, shares: str,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    a, b = (_weights(tmp_path / f"{n}.safetensors", s) for n, s in (("a", 1), ("b", 2)))
    out = tmp_path / "s.safetensors"
    assert soup.main([str(out), str(a), str(b), "--shares", shares]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--shares" in err[0]
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_spacing_from_names_the_weights_the_ingredients_started_from(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    a, b, root = (_weights(tmp_path / f"{n}.safetensors", s) for n, s in (("a", 1), ("b", 2), ("root", 8)))
    plain = read_card(soup.write_soup(tmp_path / "plain.safetensors", [a, b]))
    assert plain["trained_relative_spacing"] == {"epipolar_px_median": 0.25}
    out = tmp_path / "s.safetensors"
    assert soup.main([str(out), str(a), str(b), "--spacing-from", str(root)]) == 0
    card = read_card(out)
    assert card["trained_relative_spacing"] == {"epipolar_px_median": 2.0}
    assert card["trained_relative_spacing_from"] == str(root)
    assert card["command"][-2:] == ["--spacing-from", str(root)]
    assert json.loads(out.with_suffix(".json").read_text())["trained_relative_spacing"] == {"epipolar_px_median": 2.0}
    for bad, field in ((tmp_path / "missing.safetensors", "no such weights file"),
                       (save_weights(CascadeMVSNet(ModelConfig.ramvsnet(**TINY)), tmp_path / "bare.safetensors",
                                     {"seed": 0}), "trained_relative_spacing")):
        capsys.readouterr()
        assert soup.main([str(tmp_path / "t.safetensors"), str(a), str(b), "--spacing-from", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and field in err[0] and str(bad) in err[0]
        assert not (tmp_path / "t.safetensors").exists()
