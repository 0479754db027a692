"""``train --rerun`` writes what docs/RECORDING.md documents for training recordings, blueprint included."""

from __future__ import annotations

from pathlib import Path

import pytest

from ramvsnet.cli import main

pytest.importorskip("rerun")


def test_train_rerun_writes_the_documented_entities(tiny_scene: Path, tmp_path: Path) -> None:
    from workbench.recording.reader import read_component, read_contents

    recording = tmp_path / "train.rrd"
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(tmp_path / "run"),
                 "--max-steps", "2", "--set", "rerun_volume_every=1", "--set", "distance_start_epoch=0",
                 "--rerun", str(recording), "--quiet"])
    assert code == 0
    contents = read_contents(recording)
    expected = {"train/total", "train/lr", "train/grad_norm", "train/depth/stage1", "train/depth/stage3",
                "train/distance/stage1", "train_volumes/stage1/prob", "train_volumes/stage1/sdf",
                "train_volumes/stage3/depth"}
    assert expected <= set(contents.entities), sorted(contents.entities)
    assert contents.entities["train/total"].times == {"step": [0, 1]}
    assert contents.blueprint_entities, "the blueprint is stored in the file"
    assert set(read_component(recording, "train/lr", "Scalars:scalars", "step")) == {0, 1}
    assert not list(tmp_path.glob(".train.tmp-*")), "no temporary file left"


def test_the_workbench_exports_the_same_recorder() -> None:
    from ramvsnet.training.rerun_log import TrainingRecorder
    from workbench.recording import TrainingRecorder as WorkbenchRecorder

    assert WorkbenchRecorder is TrainingRecorder
