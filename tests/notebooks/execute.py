"""Executing the notebooks of ``notebooks/`` in a kernel of the current interpreter.

Used by ``tests/notebooks/test_notebooks.py``, and to refresh the outputs saved in the notebooks (so that GitHub
shows their figures)::

    .venv/bin/python -m tests.notebooks.execute            # re-executes every notebook and saves it in place
    .venv/bin/python -m tests.notebooks.execute notebooks/02_theta_sweep.ipynb

The kernel is an ``ipykernel`` started with ``sys.executable`` from a kernel spec written into a temporary folder,
so a clean clone needs no ``jupyter kernelspec install`` and never picks up another interpreter's ``python3``.
Notebooks write their files under ``$RAMVSNET_NOTEBOOK_OUT`` (here: a temporary folder), never into the repository.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import nbformat
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import AsyncKernelManager
from nbclient import NotebookClient

__all__ = ["NOTEBOOKS", "OUT_ENV", "execute_notebook", "image_outputs", "kernel_manager"]

REPO = Path(__file__).resolve().parents[2]
NOTEBOOKS_DIR = REPO / "notebooks"
#: The notebooks, in reading order.
NOTEBOOKS = (NOTEBOOKS_DIR / "01_pixel_volumes.ipynb", NOTEBOOKS_DIR / "02_theta_sweep.ipynb",
             NOTEBOOKS_DIR / "03_foreign_network.ipynb")
#: Environment variable naming the folder the notebooks write into.
OUT_ENV = "RAMVSNET_NOTEBOOK_OUT"
KERNEL_NAME = "ramvsnet-notebook-python"
#: What the saved notebooks declare (the name any Jupyter resolves to its default Python kernel).
SAVED_KERNELSPEC = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}


def kernel_manager(spec_root: Path) -> AsyncKernelManager:
    """A kernel manager for an ipykernel running ``sys.executable``; its kernel spec is written under ``spec_root``."""
    spec_dir = spec_root / KERNEL_NAME
    spec_dir.mkdir(parents=True, exist_ok=True)
    spec = {"argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
            "display_name": "Python (ramvsnet tests)", "language": "python"}
    (spec_dir / "kernel.json").write_text(json.dumps(spec), encoding="utf-8")
    specs = KernelSpecManager(kernel_dirs=[str(spec_root)], ensure_native_kernel=False)
    return AsyncKernelManager(kernel_name=KERNEL_NAME, kernel_spec_manager=specs)


def kernel_environment(out_dir: Path) -> dict[str, str]:
    """The kernel's environment: ours, plus the output folder, the repository on PYTHONPATH (works without an
    editable install) and no MPLBACKEND override (the notebooks use the inline backend)."""
    env = dict(os.environ)
    env[OUT_ENV] = str(out_dir)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.pop("MPLBACKEND", None)
    return env


def execute_notebook(path: Path, out_dir: Path, cell_timeout_s: int = 300) -> nbformat.NotebookNode:
    """Execute the notebook at ``path`` (working directory: its folder) and return it with its outputs.

    The notebook writes into a subfolder of ``out_dir`` named after itself (``$RAMVSNET_NOTEBOOK_OUT``).

    Raises:
        nbclient.exceptions.CellExecutionError: a cell raised (the notebook's traceback is in the message).
    """
    nb = nbformat.read(path, as_version=4)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ramvsnet-kernel-") as spec_root:
        client = NotebookClient(nb, km=kernel_manager(Path(spec_root)), timeout=cell_timeout_s,
                                record_timing=False, resources={"metadata": {"path": str(path.parent)}})
        client.execute(env=kernel_environment(out_dir))
    nb.metadata["kernelspec"] = dict(SAVED_KERNELSPEC)
    return nb


def image_outputs(nb: nbformat.NotebookNode) -> int:
    """Number of outputs of ``nb`` that carry a PNG image."""
    return sum("image/png" in output.get("data", {}) for cell in nb.cells if cell.cell_type == "code"
               for output in cell.get("outputs", []))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.notebooks.execute",
                                     description="Re-execute notebooks and save them in place, with outputs.")
    parser.add_argument("notebooks", nargs="*", type=Path, help="default: all of notebooks/")
    args = parser.parse_args(argv)
    paths = [p.resolve() for p in args.notebooks] or list(NOTEBOOKS)
    root = os.environ.get(OUT_ENV)
    with tempfile.TemporaryDirectory(prefix="ramvsnet-notebooks-") as scratch:
        for path in paths:
            nb = execute_notebook(path, Path(root or scratch))
            nbformat.write(nb, path)
            print(f"executed {path.relative_to(REPO) if path.is_relative_to(REPO) else path}: "
                  f"{image_outputs(nb)} images, {path.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
