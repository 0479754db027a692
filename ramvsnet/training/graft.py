"""Grafting re-fitted parameters back into the weights they were re-fitted from.

A re-fit trains a few parameters of a weights file and freezes the rest (``train --init BASE --set
'trainable=["distance_heads.2"]'``, ``TrainConfig.trainable``). Its run folder holds a plain training card, which
lacks what ``BASE``'s card knew (a soup's ingredients, the trained epipolar step, the θ selection). The graft is
``BASE`` with the re-fitted tensors taken from the run, and ``BASE``'s card with a ``graft`` entry added:

- ``prefixes``: the parameter-name prefixes taken from the re-fit (at a dot, as ``trainable`` names them);
- ``from``: the re-fit's path, sha256 and card (its ``train`` command, seed, steps and ``wall_s``);
- ``tensors``: the names taken, and ``parameters``: how many numbers they hold;
- ``previous``: BASE's own ``graft`` entry, when BASE was itself grafted.

The config is ``BASE``'s (its θ, fusion and plane settings too). It is checked, not trusted: both files hold the
same architecture (the config up to the inference settings a soup may differ in, and the tensor names, shapes and
dtypes); every tensor outside the prefixes is bit-identical in both (so the re-fit really froze the rest, its batch
norms included); the tensors taken are finite; and where the re-fit's card records the file it started from
(``initialised_from.sha256``), that is ``BASE``. A re-fit of other weights, or one that trained more than it says,
is refused.

``python -m ramvsnet.training.graft BASE.safetensors --from RUN/model.safetensors --prefix distance_heads.2
[--prefix ...] --write OUT.safetensors`` writes ``OUT`` and ``OUT.json`` (atomically; OUT may be BASE); a file
that does not qualify gets one line naming it and the field, exit 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from ramvsnet.errors import InputError

__all__ = ["graft_tensors", "matches_prefix", "write_graft"]


def matches_prefix(name: str, prefixes: Sequence[str]) -> bool:
    """Whether the parameter ``name`` lies under one of ``prefixes`` at a dot (``distance_heads.2`` covers
    ``distance_heads.2.conv.weight``, not ``distance_heads.20.conv.weight``)."""
    return any(name == p or name.startswith(p.rstrip(".") + ".") for p in prefixes)


def graft_tensors(base: dict[str, torch.Tensor], refit: dict[str, torch.Tensor], prefixes: Sequence[str],
                  base_label: str = "base", refit_label: str = "refit") -> dict[str, torch.Tensor]:
    """``base`` with the tensors under ``prefixes`` taken from ``refit``.

    Raises:
        InputError: naming ``refit_label`` when its tensors differ from ``base``'s in names, shapes or dtypes, when
            no tensor lies under a prefix, or when a tensor outside the prefixes is not bit-identical.
    """
    missing, extra = sorted(set(base) - set(refit)), sorted(set(refit) - set(base))
    if missing or extra:
        raise InputError(refit_label, "tensors",
                         f"differ from {base_label}'s: missing {missing[:3]}, extra {extra[:3]}")
    for prefix in prefixes:
        if not any(matches_prefix(name, [prefix]) for name in base):
            raise InputError(refit_label, "--prefix", f"{prefix!r} names no tensor of the model")
    out = {}
    for name, t in base.items():
        other = refit[name]
        if other.shape != t.shape or other.dtype != t.dtype:
            raise InputError(refit_label, name, f"is {tuple(other.shape)} {other.dtype}, {base_label} has "
                                                f"{tuple(t.shape)} {t.dtype}")
        if matches_prefix(name, prefixes):
            if other.is_floating_point() and not bool(torch.isfinite(other).all()):
                raise InputError(refit_label, name, "holds NaN or infinite values (a diverged re-fit)")
            out[name] = other.clone()
        elif not torch.equal(other, t):
            raise InputError(refit_label, name, f"differs from {base_label}'s outside the grafted prefixes "
                                                f"{list(prefixes)}: not a re-fit of {base_label} with only those "
                                                "trainable")
        else:
            out[name] = t.clone()
    return out


def write_graft(base: Path, refit: Path, prefixes: Sequence[str], out: Path) -> Path:
    """Writes ``base`` with ``refit``'s tensors under ``prefixes`` to ``out`` (and ``out.json``); see the module
    docstring for the card and the checks.

    Raises:
        InputError: naming the file and the field that keeps the graft from being made.
    """
    from ramvsnet.io.digest import sha256_of
    from ramvsnet.models.cascade import CascadeMVSNet
    from ramvsnet.models.weights import read_card, read_config, read_tensors, save_weights_and_card
    from ramvsnet.training.soup import architecture

    base, refit, out = Path(base), Path(refit), Path(out)
    if not prefixes or not all(isinstance(p, str) and p.strip(".") for p in prefixes):
        raise InputError("graft", "--prefix", f"needs one or more parameter-name prefixes, got {list(prefixes)!r}")
    base_config, refit_config = read_config(base), read_config(refit)
    wanted = architecture(base_config)
    for key, value in architecture(refit_config).items():
        if value != wanted[key]:
            raise InputError(str(refit), f"config.{key}",
                             f"is {value!r}, {base} has {wanted[key]!r}: not the same model")
    refit_card = read_card(refit)
    started = refit_card.get("initialised_from")
    if isinstance(started, dict) and "sha256" in started and started["sha256"] != (base_sha := sha256_of(base)):
        raise InputError(str(refit), "initialised_from.sha256",
                         f"is {str(started['sha256'])[:12]}…, {base} is {base_sha[:12]}…: re-fitted from other weights")
    tensors = graft_tensors(read_tensors(base), read_tensors(refit), prefixes, str(base), str(refit))
    taken = sorted(name for name in tensors if matches_prefix(name, prefixes))
    model = CascadeMVSNet(base_config)
    model.load_state_dict(tensors, strict=True)
    card: dict[str, Any] = dict(read_card(base))
    previous = card.get("graft")
    card["graft"] = {
        "prefixes": list(prefixes),
        "from": {"path": str(refit), "sha256": sha256_of(refit), "card": refit_card},
        "tensors": taken,
        "parameters": int(sum(tensors[name].numel() for name in taken)),
        "command": ["python", "-m", "ramvsnet.training.graft", str(base), "--from", str(refit),
                    *[arg for p in prefixes for arg in ("--prefix", p)], "--write", str(out)],
    }
    if previous is not None:  # a graft onto a grafted file keeps the earlier record
        card["graft"]["previous"] = previous
    return save_weights_and_card(model, out, card)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ramvsnet.training.graft", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("base", type=Path, help="the weights the re-fit started from (.safetensors)")
    parser.add_argument("--from", dest="refit", type=Path, required=True, metavar="RUN/model.safetensors",
                        help="the re-fit's exported weights")
    parser.add_argument("--prefix", action="append", required=True,
                        help="a parameter-name prefix to take from the re-fit (repeatable), e.g. distance_heads.2")
    parser.add_argument("--write", type=Path, required=True, metavar="OUT.safetensors",
                        help="the grafted weights (and OUT.json); may equal BASE")
    args = parser.parse_args(argv)
    try:
        path = write_graft(args.base, args.refit, args.prefix, args.write)
    except InputError as error:
        print(f"graft: error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {path} and {path.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
