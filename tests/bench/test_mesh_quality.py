"""bench.mesh_quality: the SDF-mesh target's keys from a run's eval output, and the commands that make them."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from bench import mesh_quality


def _metrics(sdf: float, tsdf: float) -> dict:
    return {"points_dtu": {"accuracy": 1.0, "completeness": 1.5, "overall": 1.25},
            "mesh": {"accuracy": sdf - 0.5, "completeness": sdf + 0.5, "overall": sdf},
            "mesh_tsdf": {"accuracy": tsdf - 0.25, "completeness": tsdf + 0.25, "overall": tsdf}}


def test_gap_is_sdf_minus_tsdf() -> None:
    keys = mesh_quality.mesh_metrics(_metrics(sdf=2.535, tsdf=2.534), seed=1234)
    assert keys["mesh_quality_seed1234_gap"] == pytest.approx(0.001)
    assert keys["mesh_quality_seed1234_sdf_accuracy"] == pytest.approx(2.035)
    assert keys["mesh_quality_seed1234_tsdf_completeness"] == pytest.approx(2.784)
    assert keys["mesh_quality_seed1234_fused_overall"] == 1.25
    assert len(keys) == 8 and all(isinstance(v, float) for v in keys.values())


def test_commands_run_the_scene_as_the_rows_do(tmp_path: Path) -> None:
    commands = mesh_quality.scene_commands(777, tmp_path / "s", tmp_path / "r")
    assert [c[0] for c in commands] == ["synth", "infer", "fuse", "mesh", "eval"]
    assert commands[0][commands[0].index("--seed") + 1] == "777"
    assert "--save-volumes" in commands[1] and "--weights" not in commands[1]
    chosen = mesh_quality.scene_commands(777, tmp_path / "s", tmp_path / "r", weights=tmp_path / "w.safetensors")
    assert chosen[1][chosen[1].index("--weights") + 1] == str(tmp_path / "w.safetensors")


def test_a_failing_step_names_the_command_and_its_last_line(monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(args: list[str], **_: object) -> subprocess.CompletedProcess:
        stderr = "warning: x\nerror: w.safetensors: no such file\n"
        return subprocess.CompletedProcess(args, 2, stdout=None, stderr=stderr)

    monkeypatch.setattr(mesh_quality.subprocess, "run", fail)
    with pytest.raises(RuntimeError, match=r"ramvsnet synth \(seed 5\) exited with 2: error: w.safetensors"):
        mesh_quality.run(seeds=(5,))


def test_fused_run_is_made_once_per_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """bench.run hands mesh_command and mesh_quality one folder: the seed's scene is rendered, inferred and fused
    on the first call only; a folder left without the mark (a run cut off) is made again."""
    made: list[str] = []

    def fake(command: list[str], seed: int) -> None:
        made.append(command[0])
        if command[0] == "fuse":
            Path(command[1]).mkdir(parents=True, exist_ok=True)

    monkeypatch.setattr(mesh_quality, "_ramvsnet", fake)
    first = mesh_quality.fused_run(1234, tmp_path)
    again = mesh_quality.fused_run(1234, tmp_path)
    assert first == again and made == ["synth", "infer", "fuse"]
    (first.parent / mesh_quality.FUSED_MARK).unlink()
    mesh_quality.fused_run(1234, tmp_path)
    assert made == ["synth", "infer", "fuse"] * 2
    mesh_quality.fused_run(777, tmp_path)
    assert len(made) == 9
