"""Cards from a recipe (ramvsnet/training/card.py): the shipped recipe reproduces the shipped cards, the checks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ramvsnet.errors import InputError
from ramvsnet.models.weights import read_card
from ramvsnet.training import card

ROOT = Path(__file__).resolve().parents[2]
RECIPE = ROOT / "ramvsnet" / "weights" / "recipe.json"
RESULTS = ROOT / "bench" / "results.json"
MODELS = ("ramvsnet", "casmvsnet")


def _results() -> dict:
    return json.loads(RESULTS.read_text())


def _recipe_dict() -> dict:
    return json.loads(RECIPE.read_text())


def _write(tmp_path: Path, raw: dict) -> Path:
    path = tmp_path / "recipe.json"
    path.write_text(json.dumps(raw))
    return path


@pytest.mark.parametrize("model", MODELS)
def test_shipped_recipe_reproduces_the_shipped_card(model: str) -> None:
    """The committed recipe and the shipped soup card give the shipped card's chain, notes and held-out keys: a
    recipe or a card that drifted from the other fails here. The figures are the card's own (measured when the
    file shipped; a later ``make bench`` may re-measure bench/results.json, timings included)."""
    shipped = json.loads((ROOT / "ramvsnet" / "weights" / f"{model}.json").read_text())
    built = card.build_card(card.load_recipe(RECIPE), read_card(ROOT / "ramvsnet" / "weights" /
                                                               f"{model}.safetensors"), shipped["held_out"])
    assert sorted(built) == sorted(shipped)
    for key in shipped:
        assert built[key] == shipped[key], key
    assert built["command"][:3] == ["python", "-m", "ramvsnet.training.soup"]
    assert len([line for line in built["command_chain"] if " train " in line]) == len(shipped["soup"]["ingredients"])


def test_chain_fills_every_placeholder() -> None:
    recipe = card.load_recipe(RECIPE)
    for model in MODELS:
        chain = card.command_chain(recipe, model)
        assert not any("{" in line and "}" in line and "{model" in line for line in chain)
        trains = [line for line in chain if " train " in line]
        assert [f"--set seed={item.seed}" in line for item, line in zip(recipe.ingredients, trains)] == \
               [True] * len(trains)
        assert all(f"--model {model}" in line for line in trains)
    ra, cas = (card.command_chain(recipe, model) for model in MODELS)
    assert "model.aggregation" in " ".join(ra) and "model.aggregation" not in " ".join(cas)


def test_seed_that_differs_from_the_soup_is_refused(tmp_path: Path) -> None:
    raw = _recipe_dict()
    raw["ingredients"][2]["seed"] += 100
    recipe = card.load_recipe(_write(tmp_path, raw))
    with pytest.raises(InputError, match=r"ingredients\[2\]\.seed.*seed 12"):
        card.build_card(recipe, read_card(ROOT / "ramvsnet" / "weights" / "ramvsnet.safetensors"), _results())


def test_ingredient_count_that_differs_is_refused(tmp_path: Path) -> None:
    raw = _recipe_dict()
    count = len(raw["ingredients"])
    raw["ingredients"].pop()
    recipe = card.load_recipe(_write(tmp_path, raw))
    with pytest.raises(InputError, match=f"ingredients: lists {count - 1}, the soup has {count}"):
        card.build_card(recipe, read_card(ROOT / "ramvsnet" / "weights" / "casmvsnet.safetensors"), _results())


def test_ingredient_without_wall_time_is_refused() -> None:
    soup_card = read_card(ROOT / "ramvsnet" / "weights" / "casmvsnet.safetensors")
    del soup_card["soup"]["ingredients"][4]["card"]["wall_s"]
    with pytest.raises(InputError, match=r"ingredients\[4\]: the soup's ingredient card has no finite wall_s"):
        card.build_card(card.load_recipe(RECIPE), soup_card, _results())


def test_a_grafted_refit_adds_its_wall_time_and_needs_one() -> None:
    soup_card = read_card(ROOT / "ramvsnet" / "weights" / "ramvsnet.safetensors")
    plain = card.build_card(card.load_recipe(RECIPE), soup_card, _results())
    soup_card["graft"] = {"prefixes": ["distance_heads.2"], "from": {"card": {"wall_s": 600.4}}}
    built = card.build_card(card.load_recipe(RECIPE), soup_card, _results())
    assert built["training_wall_s"] == pytest.approx(plain["training_wall_s"] + 600.4)
    assert built["training_wall_s_note"].endswith(" s, and the grafted re-fit's 600 s")
    soup_card["graft"] = {"from": {"card": {"wall_s": 10.0}}, "previous": {"from": {"card": {"wall_s": 600.4}}}}
    twice = card.build_card(card.load_recipe(RECIPE), soup_card, _results())
    assert twice["training_wall_s"] == pytest.approx(plain["training_wall_s"] + 610.4)
    assert twice["training_wall_s_note"].endswith(" s, and the grafted re-fit's 600 s, and the grafted re-fit's 10 s")
    for broken in ({"from": {"card": {}}}, {"from": "run"}, {"from": {"card": {"wall_s": 1.0}}, "previous": {}}):
        soup_card["graft"] = broken
        with pytest.raises(InputError, match="graft.from card has no finite wall_s"):
            card.build_card(card.load_recipe(RECIPE), soup_card, _results())


def test_missing_result_names_the_key() -> None:
    results = _results()
    results.pop("ablation_motorcycle_casmvsnet_abs_rel")
    with pytest.raises(InputError, match="bench.json: ablation_motorcycle_casmvsnet_abs_rel: is missing"):
        card.build_card(card.load_recipe(RECIPE), read_card(ROOT / "ramvsnet" / "weights" / "casmvsnet.safetensors"),
                        results, "bench.json")


@pytest.mark.parametrize(("change", "message"), [
    (lambda raw: raw.pop("train"), "train: is missing"),
    (lambda raw: raw.update(train="ramvsnet train --seed {sed}"), "train: uses the unknown placeholder {sed}"),
    (lambda raw: raw.update(round="22"), 'round: must be an integer, got "22"'),
    (lambda raw: raw["ingredients"][0].update(seed="ten"), r"ingredients\[0\]\.seed: must be an integer"),
    (lambda raw: raw["after_soup"].pop("casmvsnet"), "after_soup.casmvsnet: is missing"),
    (lambda raw: raw.update(synth="ramvsnet synth"), "synth: must be a list, got"),
])
def test_bad_recipe_is_one_error_naming_the_field(tmp_path: Path, change, message: str) -> None:
    raw = _recipe_dict()
    change(raw)
    with pytest.raises(InputError, match=message):
        card.load_recipe(_write(tmp_path, raw))


def test_command_line_writes_weights_and_card(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, results = tmp_path / "cas.safetensors", tmp_path / "results.json"
    shipped = json.loads((ROOT / "ramvsnet" / "weights" / "casmvsnet.json").read_text())
    results.write_text(json.dumps(shipped["held_out"]))
    code = card.main([str(ROOT / "ramvsnet" / "weights" / "casmvsnet.safetensors"), "--recipe", str(RECIPE),
                      "--results", str(results), "--write", str(out)])
    assert code == 0
    written = json.loads(out.with_suffix(".json").read_text())
    assert written == read_card(out)
    assert written["recipe_round"] == card.load_recipe(RECIPE).round
    assert "62 held-out figures" in capsys.readouterr().out


def test_command_line_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "never.safetensors"
    code = card.main([str(ROOT / "ramvsnet" / "weights" / "casmvsnet.safetensors"), "--recipe",
                      str(tmp_path / "absent.json"), "--results", str(RESULTS), "--write", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0] == f"card: error: {tmp_path / 'absent.json'}: recipe file does not exist"
    assert not out.exists() and not out.with_suffix(".json").exists()
