"""The shipped weights' cards, built from a recipe file instead of by hand.

A shipped weights file is the end of a chain: ``synth`` commands make the data, fine-tunes of one base start from
it, a soup averages them, and (RA-MVSNet) a distance calibration and a θ selection follow. The soup's card already
holds every ingredient's own card (its exact ``train`` command, seed, wall time); what it lacks is the chain as a
user would re-run it, with placeholders for the folders, and the held-out figures ``bench`` measured on the result.

A recipe (JSON, ``ramvsnet/weights/recipe.json`` for the shipped files) names them once for both models:

- ``round`` (int), ``base`` (the first line of the chain: where the base weights come from), ``synth`` (the data's
  commands), ``train`` (one ingredient's command), ``soup`` and ``ingredient_path`` (the soup's command and one
  ingredient's path in it), ``after_soup`` (per model, the commands after the soup), ``command_paths`` (what the
  placeholders stand for), ``schedule_note``, ``held_out_keys`` and ``held_out_how``;
- ``ingredients``: in the soup's order, each ``{"data": placeholder, "seed": int, "options": extra options}``;
- ``model_options`` and ``model_notes``: per model, the text that ``train`` and ``schedule_note`` take as
  ``{model_options}`` and ``{model_note}``; ``model_keys``: per model, held-out keys only its card has.

Templates are Python format strings over ``model``, ``data``, ``seed``, ``options``, ``model_options``,
``model_note``, ``ingredients`` (the soup's ingredient paths) and ``count`` (how many). The card is checked against
the soup it describes: as many ingredients, in the same order, with the same seeds and the model's name, so a
recipe that drifts from the weights is refused rather than written. Where re-fits were grafted onto the soup
(``training/graft.py``; the chain's commands for them belong in ``after_soup``), their recorded wall times count
in the card's total.

``python -m ramvsnet.training.card WEIGHTS --recipe RECIPE.json --results bench/results.json [--write OUT]``
prints the chain (or writes the weights with the new card to OUT and OUT's ``.json``, atomically); a bad recipe,
a missing result or a soup that does not match gets one line naming the file and the field, exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ramvsnet.errors import InputError
from ramvsnet.io.json_object import parse_json_object

__all__ = ["Ingredient", "Recipe", "build_card", "command_chain", "held_out_keys", "load_recipe", "main",
           "soup_command"]

_TEXT_FIELDS = ("base", "train", "soup", "ingredient_path", "command_paths", "schedule_note", "held_out_how")
_MODELS = ("ramvsnet", "casmvsnet")
_JSON_KINDS = {int: "an integer", str: "a string", list: "a list", dict: "an object"}


@dataclass(frozen=True)
class Ingredient:
    """One fine-tune of the soup: ``data`` the placeholder of its data folder (e.g. ``DATA17``), ``seed`` its
    training seed, ``options`` the text its ``train`` command adds (e.g. crop options), spaces included."""

    data: str
    seed: int
    options: str


@dataclass(frozen=True)
class Recipe:
    """A parsed recipe file (see the module docstring); ``path`` is where it was read, for error messages."""

    path: str
    round: int
    base: str
    synth: tuple[str, ...]
    train: str
    soup: str
    ingredient_path: str
    after_soup: dict[str, tuple[str, ...]]
    command_paths: str
    schedule_note: str
    held_out_keys: tuple[str, ...]
    held_out_how: str
    ingredients: tuple[Ingredient, ...]
    model_options: dict[str, str]
    model_notes: dict[str, str]
    model_keys: dict[str, tuple[str, ...]]


def load_recipe(path: str | Path) -> Recipe:
    """Reads and checks a recipe file.

    Raises:
        InputError: naming the file and the field that is missing or of the wrong type.
    """
    label = str(path)
    raw = _read_json_object(path, "recipe file")

    def need(key: str, kind: type) -> Any:
        if key not in raw:
            raise InputError(label, key, "is missing")
        value = raw[key]
        if not isinstance(value, kind) or isinstance(value, bool):
            raise InputError(label, key, f"must be {_JSON_KINDS[kind]}, got {json.dumps(value)[:40]}")
        return value

    def strings(key: str, value: Any) -> tuple[str, ...]:
        if not isinstance(value, list) or not all(isinstance(item, str) for item in value):
            raise InputError(label, key, "must be a list of strings")
        return tuple(value)

    def per_model(key: str, convert) -> dict[str, Any]:
        table = need(key, dict)
        missing = [model for model in _MODELS if model not in table]
        if missing:
            raise InputError(label, f"{key}.{missing[0]}", "is missing")
        return {model: convert(f"{key}.{model}", value) for model, value in table.items()}

    def text(key: str, value: Any) -> str:
        if not isinstance(value, str):
            raise InputError(label, key, "must be a string")
        return value

    ingredients = []
    for i, item in enumerate(need("ingredients", list)):
        if not isinstance(item, dict):
            raise InputError(label, f"ingredients[{i}]", "must be an object with data, seed and options")
        data, seed, options = item.get("data"), item.get("seed"), item.get("options", "")
        if not isinstance(data, str) or not data:
            raise InputError(label, f"ingredients[{i}].data", "must be a non-empty string")
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise InputError(label, f"ingredients[{i}].seed", "must be an integer")
        if not isinstance(options, str):
            raise InputError(label, f"ingredients[{i}].options", "must be a string")
        ingredients.append(Ingredient(data=data, seed=seed, options=options))
    if len(ingredients) < 1:
        raise InputError(label, "ingredients", "needs at least one ingredient")
    recipe = Recipe(path=label, round=need("round", int), synth=strings("synth", need("synth", list)),
                    after_soup=per_model("after_soup", strings),
                    held_out_keys=strings("held_out_keys", need("held_out_keys", list)),
                    ingredients=tuple(ingredients), model_options=per_model("model_options", text),
                    model_notes=per_model("model_notes", text), model_keys=per_model("model_keys", strings),
                    **{key: need(key, str) for key in _TEXT_FIELDS})
    for model in _MODELS:  # every template must fill: a typo in a placeholder is the recipe's error, found here
        command_chain(recipe, model)
        _fill(recipe, "schedule_note", recipe.schedule_note, model=model, model_note=recipe.model_notes[model],
              count=len(recipe.ingredients))
        held_out_keys(recipe, model)
    return recipe


def _read_json_object(path: str | Path, what: str) -> dict[str, Any]:
    """The JSON object in the file ``path``; InputError naming the file when it is absent, unreadable or not one."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(path, "", f"{what} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, "", f"is not a readable {what} ({exc})") from None
    return parse_json_object(text, path, "")


def _finite_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _fill(recipe: Recipe, field: str, template: str, **values: Any) -> str:
    try:
        return template.format_map(values)
    except KeyError as exc:
        raise InputError(recipe.path, field, f"uses the unknown placeholder {{{exc.args[0]}}}") from None
    except (ValueError, IndexError) as exc:
        raise InputError(recipe.path, field, f"is not a valid template ({exc})") from None


def command_chain(recipe: Recipe, model: str) -> list[str]:
    """The chain a user re-runs for ``model``: base, synth, one ``train`` per ingredient, the soup and what follows
    it, with the recipe's placeholders for the folders."""
    if model not in recipe.model_options:
        raise InputError(recipe.path, "model_options", f"has no entry for model {model!r}")
    trains = [_fill(recipe, "train", recipe.train, model=model, data=item.data, seed=item.seed,
                    options=item.options, model_options=recipe.model_options[model])
              for item in recipe.ingredients]
    after = [_fill(recipe, f"after_soup.{model}", line, model=model) for line in recipe.after_soup[model]]
    return [_fill(recipe, "base", recipe.base, model=model), *recipe.synth, *trains, soup_command(recipe, model),
            *after]


def soup_command(recipe: Recipe, model: str) -> str:
    """The chain's soup command for ``model`` (the card's ``command``, split at spaces)."""
    paths = " ".join(_fill(recipe, "ingredient_path", recipe.ingredient_path, seed=item.seed, data=item.data)
                     for item in recipe.ingredients)
    return _fill(recipe, "soup", recipe.soup, model=model, ingredients=paths, count=len(recipe.ingredients))


def held_out_keys(recipe: Recipe, model: str) -> list[str]:
    """The results keys ``model``'s card holds: the shared templates, then the model's own."""
    shared = [_fill(recipe, "held_out_keys", key, model=model) for key in recipe.held_out_keys]
    return shared + list(recipe.model_keys.get(model, ()))


def build_card(recipe: Recipe, card: dict[str, Any], results: dict[str, Any],
               results_label: str = "results") -> dict[str, Any]:
    """``card`` (a soup's card, possibly calibrated and θ-selected) with the recipe's chain, notes, wall time and
    held-out figures added.

    Raises:
        InputError: the card has no soup, or its ingredients differ from the recipe's (count, seed, model), or a
            held-out key is missing from ``results`` or not a finite number.
    """
    soup = card.get("soup")
    if not isinstance(soup, dict) or not isinstance(soup.get("ingredients"), list):
        raise InputError(recipe.path, "ingredients", "the weights' card has no soup.ingredients to describe")
    cards = [entry.get("card", {}) for entry in soup["ingredients"]]
    if len(cards) != len(recipe.ingredients):
        raise InputError(recipe.path, "ingredients", f"lists {len(recipe.ingredients)}, the soup has {len(cards)}")
    models = {c.get("model") for c in cards}
    if len(models) != 1 or None in models:
        raise InputError(recipe.path, "ingredients", f"the soup's ingredients are of models {sorted(map(str, models))}")
    model = models.pop()
    for i, (item, own) in enumerate(zip(recipe.ingredients, cards)):
        if own.get("seed") != item.seed:
            raise InputError(recipe.path, f"ingredients[{i}].seed", f"is {item.seed}, the soup's ingredient {i} "
                                                                    f"was trained with seed {own.get('seed')}")
    walls = []
    for i, own in enumerate(cards):
        wall = own.get("wall_s")
        if not _finite_number(wall):
            raise InputError(recipe.path, f"ingredients[{i}]", "the soup's ingredient card has no finite wall_s")
        walls.append(float(wall))
    wall_note = f"sum of the {len(walls)} fine-tunes' recorded wall times: " + ", ".join(f"{w:.0f}" for w in walls)
    for refit_wall in _grafted_walls(recipe, card.get("graft")):  # re-fits grafted on (training/graft.py)
        walls.append(refit_wall)
        wall_note += f" s, and the grafted re-fit's {refit_wall:.0f}"
    lines = command_chain(recipe, model)
    figures = {}
    for key in held_out_keys(recipe, model):
        value = results.get(key)
        if not _finite_number(value):
            raise InputError(results_label, key, "is missing or not a finite number; run the bench that makes it")
        figures[key] = value
    out = dict(card)
    out.update({
        "model": model,
        "command": soup_command(recipe, model).split(),
        "command_chain": lines,
        "command_paths": recipe.command_paths,
        "schedule_note": _fill(recipe, "schedule_note", recipe.schedule_note, model=model,
                               model_note=recipe.model_notes[model], count=len(recipe.ingredients)),
        "training_wall_s": sum(walls),
        "training_wall_s_note": wall_note + " s",
        "held_out": figures,
        "held_out_how": recipe.held_out_how,
        "recipe_round": recipe.round,
    })
    return out


def _grafted_walls(recipe: Recipe, grafted: Any) -> list[float]:
    """The recorded wall times of the re-fits grafted onto a file, oldest first: its ``graft`` entry and the
    ``previous`` ones it keeps (training/graft.py). InputError when one has no finite ``from.card.wall_s``."""
    walls = []
    while grafted is not None:
        source = grafted.get("from") if isinstance(grafted, dict) else None
        own = source.get("card") if isinstance(source, dict) else None
        wall = own.get("wall_s") if isinstance(own, dict) else None
        if not _finite_number(wall):
            raise InputError(recipe.path, "after_soup", "the weights' graft.from card has no finite wall_s")
        walls.append(float(wall))
        grafted = grafted.get("previous")
    return walls[::-1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ramvsnet.training.card", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("weights", type=Path, help="the soup's weights (.safetensors), calibrated or not")
    parser.add_argument("--recipe", type=Path, required=True, help="recipe JSON (ramvsnet/weights/recipe.json)")
    parser.add_argument("--results", type=Path, required=True, help="bench results JSON (bench/results.json)")
    parser.add_argument("--write", type=Path, metavar="OUT.safetensors",
                        help="write the weights with the new card (and OUT.json); may equal WEIGHTS")
    args = parser.parse_args(argv)
    from ramvsnet.models.weights import load_model, read_card, save_weights_and_card

    try:
        recipe = load_recipe(args.recipe)
        results = _read_json_object(args.results, "results file")
        card = build_card(recipe, read_card(args.weights), results, str(args.results))
        if args.write is not None:
            save_weights_and_card(load_model(args.weights), args.write, card)
    except InputError as error:
        print(f"card: error: {error}", file=sys.stderr)
        return 2
    if args.write is None:
        print("\n".join(card["command_chain"]))
    else:
        print(f"wrote {args.write} and {args.write.with_suffix('.json')}: {card['model']}, "
              f"{len(card['command_chain'])} commands, {len(card['held_out'])} held-out figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
