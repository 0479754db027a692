"""``--device``: every name a user can type resolves to a device this machine has, or one line, exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.devices import resolve_device
from ramvsnet.errors import InputError


def test_auto_and_cpu() -> None:
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device(" CPU ") == torch.device("cpu")


@pytest.mark.parametrize(("text", "words"), [
    ("bogus", "unknown device"),
    ("", "unknown device"),
    ("cuda:x", "unknown device"),
    ("cuda:-1", "unknown device"),
    ("cpu:3", "unknown device"),
    ("meta", "not supported"),
])
def test_bad_names(text: str, words: str) -> None:
    with pytest.raises(InputError) as info:
        resolve_device(text)
    assert info.value.source == "--device" and words in str(info.value)


def test_cuda_without_cuda(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for text in ("cuda", "cuda:0", "cuda:99"):
        with pytest.raises(InputError, match="no usable CUDA"):
            resolve_device(text)
    assert resolve_device("auto") == torch.device("cpu")


def test_gpu_index_out_of_range(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(InputError, match="no such GPU, this machine has 2"):
        resolve_device("cuda:99")


def test_train_takes_no_mps(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(InputError, match="not supported"):
        resolve_device("mps", kinds=("cpu", "cuda"))


def _cuda_names() -> list[str]:
    return ["bogus", "cuda:99"] + ([] if torch.cuda.is_available() else ["cuda"])


@pytest.mark.parametrize("text", _cuda_names())
def test_infer_refuses_before_any_work(plane_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       text: str) -> None:
    out = tmp_path / "run"
    assert main(["infer", str(plane_scene), "--out", str(out), "--device", text, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("ramvsnet infer: error: --device: ") and not out.exists()


@pytest.mark.parametrize("text", _cuda_names())
def test_train_refuses_before_any_work(plane_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       text: str) -> None:
    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--data", str(plane_scene), "--out", str(out), "--device", text,
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("ramvsnet train: error: --device: ") and not out.exists()
