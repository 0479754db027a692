"""The notebooks of ``notebooks/`` execute top to bottom without errors and show their figures.

Each notebook runs the real pipeline (demo scene, bundled weights, 256×320, 3 views) in a kernel of this
interpreter, writing only into ``tmp_path``; about 10–30 s each. Skipped when the package ships no weights.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
pytest.importorskip("matplotlib")

from tests.notebooks.execute import NOTEBOOKS, execute_notebook, image_outputs  # noqa: E402


def _require_weights() -> None:
    from ramvsnet.errors import InputError
    from ramvsnet.inference.bundled import bundled_weights

    try:
        bundled_weights("ramvsnet")
    except InputError as error:
        pytest.skip(f"the notebooks run the bundled ramvsnet weights, which are absent: {error}")


def test_notebooks_are_listed_and_saved_with_outputs() -> None:
    """The notebooks exist, declare the standard kernel and were saved executed (GitHub shows the figures)."""
    import nbformat

    assert [p.name for p in NOTEBOOKS] == ["01_pixel_volumes.ipynb", "02_theta_sweep.ipynb",
                                           "03_foreign_network.ipynb"]
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        assert nb.metadata["kernelspec"]["name"] == "python3"
        assert image_outputs(nb) >= 1, f"{path.name} is saved without figures; run python -m tests.notebooks.execute"
        assert path.stat().st_size < 1_500_000, f"{path.name} is {path.stat().st_size} bytes; lower the figure dpi"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path: Path, tmp_path: Path) -> None:
    _require_weights()
    nb = execute_notebook(path, tmp_path / "out", cell_timeout_s=300)  # raises CellExecutionError on any error
    errors = [output for cell in nb.cells if cell.cell_type == "code" for output in cell.outputs
              if output.output_type == "error"]
    assert not errors
    assert all(cell.execution_count is not None for cell in nb.cells if cell.cell_type == "code")
    assert image_outputs(nb) >= 1
    assert (tmp_path / "out" / path.stem / "run" / "run.json").is_file(), "the notebook wrote outside its folder"
    assert not list(path.parent.glob("*/run.json")), "a notebook wrote a run folder into the repository"
