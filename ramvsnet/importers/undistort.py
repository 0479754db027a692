"""Removing lens distortion from a COLMAP model and its images, with pycolmap (COLMAP's ``image_undistorter``).

A hand-held capture reconstructed by COLMAP usually has ``SIMPLE_RADIAL``, ``RADIAL`` or ``OPENCV`` cameras;
plane sweeping needs pinhole ones. :func:`undistort_model` runs ``pycolmap.undistort_images`` (the same C++ code as
``colmap image_undistorter``, CPU only, default options: the undistorted image keeps only valid pixels, so its
size can differ by a pixel or so between views) into a work folder and returns its ``sparse/`` model (``PINHOLE``
cameras, poses and points unchanged) and ``images/`` folder, ready for
:func:`ramvsnet.importers.colmap.read_colmap_model`.
"""

from __future__ import annotations

from pathlib import Path

from ramvsnet.errors import InputError

__all__ = ["undistort_model", "undistorter_name"]


def undistorter_name() -> str:
    """What did the undistortion, for provenance: ``"pycolmap <version> undistort_images (COLMAP's
    image_undistorter, default options)"``."""
    import pycolmap

    return f"pycolmap {pycolmap.__version__} undistort_images (COLMAP's image_undistorter, default options)"


def undistort_model(model_dir: Path, images_dir: Path, work: Path, *, quiet: bool = True) -> tuple[Path, Path]:
    """Undistort the COLMAP model in ``model_dir`` and its images in ``images_dir`` into ``work``.

    Args:
        model_dir: COLMAP model folder (``cameras``, ``images``, ``points3D``; ``.bin`` or ``.txt``), already
            checked by :func:`~ramvsnet.importers.colmap.read_colmap_model`.
        images_dir: the folder its image names are relative to.
        work: a folder to create (it must not exist); it holds full copies of the images afterwards.
        quiet: hide COLMAP's per-image log lines (glog INFO on stderr).

    Returns:
        (sparse model folder, images folder) of the undistorted copy.

    Raises:
        InputError: naming ``model_dir`` when pycolmap fails or writes no model.
    """
    import pycolmap

    level = pycolmap.logging.minloglevel
    if quiet:
        pycolmap.logging.minloglevel = 2  # errors only
    try:
        pycolmap.undistort_images(str(work), str(model_dir), str(images_dir))
    except Exception as error:  # pycolmap raises RuntimeError / ValueError with C++ messages
        message = " ".join(str(error).split()) or type(error).__name__
        raise InputError(model_dir, "", f"pycolmap could not undistort this model ({message})") from None
    finally:
        pycolmap.logging.minloglevel = level
    sparse, images = work / "sparse", work / "images"
    if not (sparse / "cameras.bin").is_file() or not images.is_dir():
        raise InputError(model_dir, "", f"pycolmap's undistortion wrote no model into {work}")
    return sparse, images
