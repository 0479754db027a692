"""A weight soup: the element-wise mean of fine-tunes of one model that started from the same weights.

Fine-tunes of one set of weights on different data stay in one basin of the loss, and averaging them (Wortsman et
al., "Model soups", ICML 2022) tends to keep what each learnt while averaging out the noise of batch-1 training on a
CPU budget. This project's rounds 5 and 6 each started from the round-4 weights and each lost accuracy somewhere
(bench/RESULTS.md); their mean with round 4 is what the ingredients are for.

Rules:

- every ingredient is a weights file of this project (``models/weights.py``) with the same architecture: the
  configs may differ only in the inference settings (θ, fusion stages, fallback, plane counts, which a soup takes
  from the first ingredient), and the tensors must match by name, shape and dtype;
- floating-point tensors (weights, biases, BatchNorm running statistics) are averaged in float64 and stored in
  their dtype; integer tensors (BatchNorm's step counters) are taken from the first ingredient;
- the card records each ingredient's path, sha256 and card (``soup.ingredients``) and the command, and keeps the
  first ingredient's ``trained_relative_spacing`` (the trained epipolar step that ``infer``'s default plane counts
  follow, ``inference/planes.py``): list the weights the others were fine-tuned from first, or, when that file
  cannot be an ingredient (fine-tunes that changed an architecture switch of the weights they started from),
  name it with ``--spacing-from W``, whose card's step is kept instead. Metrics measured on the soup belong to a
  later step (θ selection, ``bench.ablation``).

Shares (``--shares 4,1``): a weighted mean, each ingredient counted with its share (normalised to sum 1). The
use is a soup grown by one ingredient: if ``A`` is the uniform soup of four fine-tunes, ``--shares 4,1`` of ``A``
and a fifth fine-tune ``B`` is the uniform soup of all five, without the four files (the card records the shares).
By default every share is 1 (the uniform soup).

``python -m ramvsnet.training.soup OUT.safetensors A.safetensors B.safetensors [...] [--shares S_A,S_B,...]
[--spacing-from W.safetensors]`` writes
the soup and its card as ``OUT.json`` next to it (both atomically); a bad ingredient or share gets one line naming
the file or option and the field, exit 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import torch

from ramvsnet.errors import InputError
from ramvsnet.io.digest import sha256_of
from ramvsnet.models.config import ModelConfig

__all__ = ["INFERENCE_FIELDS", "architecture", "soup_tensors", "write_soup"]

#: ModelConfig fields a soup's ingredients may differ in: they change inference, not the tensors' meaning.
INFERENCE_FIELDS = ("theta", "fusion_stages", "fusion_fallback", "fusion_min_kept_mass", "num_hypotheses")


def architecture(config: ModelConfig) -> dict[str, Any]:
    """The config's fields that fix what the tensors mean: all but :data:`INFERENCE_FIELDS`."""
    return {f.name: getattr(config, f.name) for f in fields(config) if f.name not in INFERENCE_FIELDS}


def _normalised(shares: Sequence[float] | None, count: int) -> list[float]:
    """Each ingredient's weight in the mean: ``shares`` over their sum (every share positive and finite), or 1/count."""
    if shares is None:
        return [1.0 / count] * count
    shares = [float(x) for x in shares]
    if len(shares) != count:
        raise InputError("soup", "--shares", f"needs one share per ingredient ({count}), got {len(shares)}")
    if not all(math.isfinite(x) and x > 0 for x in shares):
        raise InputError("soup", "--shares", f"must be positive numbers, got {shares}")
    total = sum(shares)
    return [x / total for x in shares]


def soup_tensors(ingredients: list[dict[str, torch.Tensor]], names: list[str],
                 shares: Sequence[float] | None = None) -> dict[str, torch.Tensor]:
    """The element-wise (weighted) mean of floating-point tensors (float64 sums, stored in each tensor's dtype);
    integer tensors from the first ingredient.

    Args:
        ingredients: state dicts, at least one, all with the same names, shapes and dtypes (checked).
        names: a label per ingredient for errors (its file).
        shares: one positive share per ingredient (normalised to sum 1); None for equal shares.

    Raises:
        InputError: naming the ingredient and the tensor that does not match the first, or a bad share.
    """
    if not ingredients:
        raise InputError("soup", "ingredients", "needs at least one weights file")
    weights = None if shares is None else _normalised(shares, len(ingredients))  # checked before any tensor
    first = ingredients[0]
    for label, tensors in zip(names[1:], ingredients[1:]):
        missing, extra = sorted(set(first) - set(tensors)), sorted(set(tensors) - set(first))
        if missing or extra:
            raise InputError(label, "tensors", f"differ from {names[0]}'s: missing {missing[:3]}, extra {extra[:3]}")
        for key, t in tensors.items():
            if t.shape != first[key].shape or t.dtype != first[key].dtype:
                raise InputError(label, key, f"is {tuple(t.shape)} {t.dtype}, {names[0]} has "
                                             f"{tuple(first[key].shape)} {first[key].dtype}")
    out = {}
    for key, t in first.items():
        if t.is_floating_point():
            total = torch.zeros(t.shape, dtype=torch.float64)
            if weights is None:  # the plain mean, summed then divided (the same bits as before shares existed)
                for tensors in ingredients:
                    total += tensors[key].to(torch.float64)
                total /= len(ingredients)
            else:
                for weight, tensors in zip(weights, ingredients):
                    total += weight * tensors[key].to(torch.float64)
            out[key] = total.to(t.dtype)
        else:
            out[key] = t.clone()
    return out


def write_soup(out: Path, paths: list[Path], command: list[str] | None = None,
               shares: Sequence[float] | None = None, spacing_from: Path | None = None) -> Path:
    """Writes the soup of the weights files ``paths`` to ``out`` and its card to ``out.json``.

    Args:
        out: the soup's ``.safetensors`` path (its folder is created).
        paths: two or more weights files of one architecture (see the module docstring).
        command: the command line to record (default: this module's, with these paths and shares).
        shares: one positive share per file (normalised); None for the uniform soup.
        spacing_from: a weights file whose card's ``trained_relative_spacing`` the soup keeps (the weights the
            ingredients were fine-tuned from); None for the first ingredient's.

    Returns:
        ``out``.

    Raises:
        InputError: naming the file and the field that keeps it out of the soup.
    """
    from ramvsnet.models.cascade import CascadeMVSNet
    from ramvsnet.models.weights import read_card, read_config, read_tensors, save_weights_and_card

    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise InputError("soup", "ingredients", f"needs at least two weights files, got {len(paths)}")
    weights = _normalised(shares, len(paths))
    spacing_card = None
    if spacing_from is not None:
        spacing_from = Path(spacing_from)
        if not spacing_from.is_file():
            raise InputError(str(spacing_from), "--spacing-from", "no such weights file")
        spacing_card = read_card(spacing_from)
        if "trained_relative_spacing" not in spacing_card:
            raise InputError(str(spacing_from), "trained_relative_spacing", "is not in its card")
    configs = [read_config(p) for p in paths]
    base = architecture(configs[0])
    for path, config in zip(paths[1:], configs[1:]):
        for key, value in architecture(config).items():
            if value != base[key]:
                raise InputError(str(path), f"config.{key}", f"is {value!r}, {paths[0]} has {base[key]!r}: "
                                                             "not the same architecture")
    model = CascadeMVSNet(configs[0])
    model.load_state_dict(soup_tensors([read_tensors(p) for p in paths], [str(p) for p in paths], shares),
                          strict=True)
    cards = [read_card(p) for p in paths]
    card: dict[str, Any] = {
        "soup": {
            "rule": ("uniform" if shares is None else "weighted by each ingredient's share")
                    + ": element-wise mean of the floating-point tensors (float64 sums), integer tensors from the "
                    "first ingredient; the config (θ, fusion and plane settings included) from the first",
            "ingredients": [{"path": str(p), "sha256": sha256_of(p), "share": w, "card": c}
                            for p, w, c in zip(paths, weights, cards)],
        },
        "command": command or ["python", "-m", "ramvsnet.training.soup", str(out), *map(str, paths),
                               *([] if shares is None else ["--shares", ",".join(f"{x:g}" for x in shares)]),
                               *([] if spacing_from is None else ["--spacing-from", str(spacing_from)])],
    }
    if spacing_card is not None:
        card["trained_relative_spacing"] = spacing_card["trained_relative_spacing"]
        card["trained_relative_spacing_from"] = str(spacing_from)
    elif "trained_relative_spacing" in cards[0]:
        card["trained_relative_spacing"] = cards[0]["trained_relative_spacing"]
        card["trained_relative_spacing_from"] = str(paths[0])
    out = Path(out)
    return save_weights_and_card(model, out, card)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ramvsnet.training.soup", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the soup (.safetensors); its card goes to OUT.json")
    parser.add_argument("ingredients", type=Path, nargs="+", help="two or more weights files of one model")
    parser.add_argument("--shares", default=None,
                        help="comma-separated positive shares, one per ingredient (default: equal shares)")
    parser.add_argument("--spacing-from", type=Path, default=None, metavar="W",
                        help="keep this weights file's trained_relative_spacing (the weights the ingredients were "
                             "fine-tuned from; default: the first ingredient's)")
    args = parser.parse_args(argv)
    try:
        shares = None
        if args.shares is not None:
            try:
                shares = [float(x) for x in args.shares.split(",")]
            except ValueError:
                raise InputError("soup", "--shares", f"must be comma-separated numbers, got {args.shares!r}") from None
        write_soup(args.out, args.ingredients, shares=shares, spacing_from=args.spacing_from)
    except InputError as error:
        print(f"soup: error: {error}", file=sys.stderr)
        return 2
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
