"""MVSNet view-selection files (``pair.txt``).

Layout::

    N
    <view id>
    <k> <source id> <score> <source id> <score> ...     (k pairs, best first)
    ... (N views)

Blank lines are ignored; error messages give 1-based line numbers of the file as written.
"""

from __future__ import annotations

import math
from pathlib import Path

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path

__all__ = ["PairFile", "read_pair_file", "write_pair_file"]

#: view id → its source views with scores, in file order (best first).
PairFile = dict[int, list[tuple[int, float]]]


def _int(path: Path, line_no: int, token: str, what: str) -> int:
    try:
        return int(token)
    except ValueError:
        raise InputError(path, f"line {line_no}", f"{what} must be an integer, got {token!r}") from None


def read_pair_file(path: str | Path) -> PairFile:
    """Read and validate a pair file.

    Args:
        path: the ``pair.txt`` file.

    Returns:
        :data:`PairFile`, views in file order.

    Raises:
        InputError: field ``"line L"``: a non-integer id or count, a score that is not a finite number, a
            source count that disagrees with the pairs on the line, a view listed twice, a view listing
            itself, a source listed twice for one view, a source that is not one of the views, or a view
            count that disagrees with line 1.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")  # -sig: a leading BOM is dropped
    except OSError as error:
        raise InputError(path, "", f"cannot read pair file ({error.strerror or error})") from None
    lines = [(number, line.split()) for number, line in enumerate(text.splitlines(), start=1) if line.strip()]
    if not lines:
        raise InputError(path, "line 1", "empty pair file")
    first_no, first = lines[0]
    if len(first) != 1:
        got = " ".join(first)
        raise InputError(path, f"line {first_no}", f"expected the number of views alone, got {got!r}")
    count = _int(path, first_no, first[0], "the number of views")
    body = lines[1:]
    if len(body) % 2:
        raise InputError(path, f"line {body[-1][0]}", "view id without its source line (file truncated?)")
    pairs: PairFile = {}
    source_lines: dict[int, int] = {}
    for (id_no, id_tokens), (src_no, src_tokens) in zip(body[0::2], body[1::2]):
        if len(id_tokens) != 1:
            raise InputError(path, f"line {id_no}", f"expected a view id alone, got {' '.join(id_tokens)!r}")
        view = _int(path, id_no, id_tokens[0], "the view id")
        if view in pairs:
            raise InputError(path, f"line {id_no}", f"view {view} is listed twice")
        num = _int(path, src_no, src_tokens[0], "the number of sources")
        if num < 0 or len(src_tokens) != 1 + 2 * num:
            raise InputError(path, f"line {src_no}", f"says {num} sources but lists "
                                                     f"{(len(src_tokens) - 1) / 2:g} id/score pairs")
        sources = []
        for i in range(num):
            source = _int(path, src_no, src_tokens[1 + 2 * i], "a source id")
            try:
                score = float(src_tokens[2 + 2 * i])
            except ValueError:
                raise InputError(path, f"line {src_no}", f"score must be a number, got "
                                                         f"{src_tokens[2 + 2 * i]!r}") from None
            if not math.isfinite(score):
                raise InputError(path, f"line {src_no}", f"score must be finite, got {score}")
            if source == view:
                raise InputError(path, f"line {src_no}", f"view {view} lists itself as a source")
            if any(source == seen for seen, _ in sources):
                raise InputError(path, f"line {src_no}", f"source {source} is listed twice for view {view}")
            sources.append((source, score))
        pairs[view] = sources
        source_lines[view] = src_no
    if len(pairs) != count:
        raise InputError(path, f"line {first_no}", f"says {count} views but the file lists {len(pairs)}")
    for view, sources in pairs.items():
        for source, _ in sources:
            if source not in pairs:
                raise InputError(path, f"line {source_lines[view]}",
                                 f"source {source} of view {view} is not a view of this file")
    return pairs


def write_pair_file(path: str | Path, pairs: PairFile) -> None:
    """Write ``pairs`` atomically in the layout above (views and sources in the given order)."""
    lines = [str(len(pairs))]
    for view, sources in pairs.items():
        lines.append(str(int(view)))
        lines.append(" ".join([str(len(sources))] + [f"{int(s)} {float(score)!r}" for s, score in sources]))
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
