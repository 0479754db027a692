import os
from pathlib import Path

import pytest

from ramvsnet.io.atomic import atomic_directory, atomic_path


def test_atomic_path_replaces_on_success_and_keeps_suffix(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "out.png"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.suffix == ".png" and tmp != target
        tmp.write_text("new")
        assert not target.exists()
    assert target.read_text() == "new"
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.png"]


def test_atomic_path_keeps_old_file_and_cleans_up_on_error(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_atomic_directory(tmp_path: Path) -> None:
    target = tmp_path / "run"
    target.mkdir()
    (target / "stale.txt").write_text("x")
    with atomic_directory(target) as tmp:
        (tmp / "a.txt").write_text("a")
        assert not (target / "a.txt").exists()
    assert sorted(p.name for p in target.iterdir()) == ["a.txt"]
    with pytest.raises(ValueError), atomic_directory(target) as tmp:
        (tmp / "b.txt").write_text("b")
        raise ValueError
    assert sorted(p.name for p in target.iterdir()) == ["a.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_atomic_directory_gets_the_umask_mode_not_0700(tmp_path: Path, umask: int) -> None:
    old = os.umask(umask)
    try:
        with atomic_directory(tmp_path / "run") as tmp:
            (tmp / "a.txt").write_text("x")
    finally:
        os.umask(old)
    assert (tmp_path / "run").stat().st_mode & 0o777 == 0o777 & ~umask


# --- destinations that cannot take the output: InputError naming the final path, nothing left behind ------------


def _refuse_temporaries(monkeypatch: pytest.MonkeyPatch, code: int) -> None:
    """``tempfile.mkstemp``/``mkdtemp`` fail with ``code`` (EROFS as a read-only mount gives it, also to root)."""
    import tempfile

    def refuse(*args: object, dir: object = None, **kwargs: object) -> object:
        raise OSError(code, os.strerror(code), os.path.join(str(dir), "x.tmp"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    monkeypatch.setattr(tempfile, "mkdtemp", refuse)


@pytest.mark.parametrize("code_name", ["EROFS", "EACCES"])
def test_atomic_path_on_a_folder_that_refuses_new_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        code_name: str) -> None:
    import errno

    from ramvsnet.errors import InputError

    target = tmp_path / "run" / "points.ply"
    target.parent.mkdir()
    _refuse_temporaries(monkeypatch, getattr(errno, code_name))
    with pytest.raises(InputError) as caught, atomic_path(target):
        pytest.fail("the block must not run")
    assert caught.value.source == str(target)
    assert os.strerror(getattr(errno, code_name)) in caught.value.message
    with pytest.raises(InputError) as caught, atomic_directory(tmp_path / "run2"):
        pytest.fail("the block must not run")
    assert caught.value.source == str(tmp_path / "run2")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_atomic_path_in_a_read_only_folder(tmp_path: Path) -> None:
    from ramvsnet.errors import InputError

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(InputError, match="cannot be written"), atomic_path(locked / "points.ply"):
            pass
    finally:
        locked.chmod(0o700)
    assert list(locked.iterdir()) == []


@pytest.mark.parametrize("filename", [None, "tmp"])
def test_atomic_path_full_disk_while_writing(tmp_path: Path, filename: str | None) -> None:
    """A write that runs out of space half-way: the old file stays, the half-written temporary is removed, and the
    error names the destination and the reason."""
    import errno

    from ramvsnet.errors import InputError

    target = tmp_path / "points.ply"
    target.write_text("old")
    with pytest.raises(InputError) as caught, atomic_path(target) as tmp:
        tmp.write_text("half")
        raise OSError(errno.ENOSPC, "No space left on device", None if filename is None else str(tmp))
    assert (caught.value.source, caught.value.message) == (str(target), "cannot be written (No space left on device)")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["points.ply"]


def test_atomic_path_translates_an_os_error_a_library_puts_in_its_message(tmp_path: Path) -> None:
    """safetensors (Rust) reports a full disk as ``SafetensorError: ... (os error 28)``, not as an OSError."""
    from safetensors import SafetensorError

    from ramvsnet.errors import InputError

    target = tmp_path / "w.safetensors"
    with pytest.raises(InputError, match=r"w\.safetensors: cannot be written \(No space left on device\)"), \
            atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise SafetensorError("Error while serializing: I/O error: No space left on device (os error 28)")
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_keeps_other_errors(tmp_path: Path) -> None:
    """A permission error on an input read inside the block, another errno, an interrupt: raised as they are."""
    import errno

    elsewhere = tmp_path / "inputs" / "depth.pfm"
    cases: list[BaseException] = [OSError(errno.EACCES, "Permission denied", str(elsewhere)),
                                  OSError(errno.EIO, "Input/output error"), KeyboardInterrupt(),
                                  RuntimeError("Error (os error 5)")]
    for error in cases:
        with pytest.raises(type(error)), atomic_path(tmp_path / "out" / "x.txt"):
            raise error
    assert list((tmp_path / "out").iterdir()) == []


def test_atomic_directory_names_the_file_that_failed(tmp_path: Path) -> None:
    """A full disk inside a run folder being written (the writer thread's volumes): the error names the file at
    its final path (the temporary folder is gone), for a nested atomic_path and for a raw OSError alike."""
    import errno

    from ramvsnet.errors import InputError

    target = tmp_path / "run"
    with pytest.raises(InputError) as caught, atomic_directory(target) as tmp, \
            atomic_path(tmp / "volumes" / "00000000.npz") as inner:
        inner.write_bytes(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")
    assert caught.value.source == str(target / "volumes" / "00000000.npz")
    with pytest.raises(InputError) as caught, atomic_directory(target) as tmp:
        raise OSError(errno.EDQUOT, os.strerror(errno.EDQUOT), str(tmp / "depth" / "00000001.pfm"))
    assert caught.value.source == str(target / "depth" / "00000001.pfm")
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_onto_a_folder(tmp_path: Path) -> None:
    from ramvsnet.errors import InputError

    (tmp_path / "metrics.json").mkdir()
    with pytest.raises(InputError, match="is a folder, not a file"), atomic_path(tmp_path / "metrics.json"):
        pass
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]
