from __future__ import annotations

import shutil

import torch

from ramvsnet.cli import main


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


def test_unknown_set_key_exits_2(tiny_scene, tmp_path, capsys):
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(tmp_path / "run"),
                 "--set", "no_such_key=3", "--quiet"])
    assert code == 2
    assert "no_such_key" in _one_error_line(capsys)


def test_resume_without_checkpoint_exits_2(tiny_scene, tmp_path, capsys):
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(tmp_path / "run"),
                 "--resume", "--quiet"])
    assert code == 2
    assert "checkpoint.safetensors" in _one_error_line(capsys)


def test_corrupt_checkpoint_exits_2(tiny_scene, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.safetensors").write_bytes(b"garbage")
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(run), "--resume",
                 "--quiet"])
    assert code == 2
    assert "not a readable checkpoint" in _one_error_line(capsys)


def test_scene_without_depths_exits_2(tiny_scene, tmp_path, capsys):
    shutil.rmtree(tiny_scene / "depths")
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(tmp_path / "run"),
                 "--quiet"])
    assert code == 2
    assert "depth" in _one_error_line(capsys)


def test_cli_trains_and_stops_at_max_steps(tiny_scene, tmp_path, capsys):
    run = tmp_path / "run"
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(run), "--max-steps", "1",
                 "--set", "model.num_hypotheses=[8, 4, 2]", "--quiet", "--export-on-stop"])
    assert code == 0
    assert (run / "checkpoint.safetensors").is_file() and (run / "model.safetensors").is_file()
    assert "stopped at step 1" in capsys.readouterr().out


def test_init_starts_from_weights_and_the_card_says_so(tiny_scene, tmp_path):
    """--init: every shared tensor starts from the file; a module it lacks (a separate distance network) stays
    random; the card records the file's sha256 and the random tensors; the trained relative spacing is recorded."""
    from ramvsnet.models.weights import read_card, read_tensors

    first = tmp_path / "first"
    assert main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(first), "--max-steps", "1",
                 "--quiet", "--export-on-stop"]) == 0
    second = tmp_path / "second"
    assert main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(second), "--max-steps", "1",
                 "--set", "lr=1e-12", "--set", "model.distance_network=\"separate\"", "--init",
                 str(first / "model.safetensors"), "--quiet", "--export-on-stop"]) == 0
    before, after = read_tensors(first / "model.safetensors"), read_tensors(second / "model.safetensors")
    shared = [k for k in after if k in before and "running" not in k and "num_batches" not in k]
    assert shared and all(torch.allclose(before[k], after[k], atol=1e-6) for k in shared)
    card = read_card(second / "model.safetensors")
    init = card["initialised_from"]
    assert init["path"].endswith("model.safetensors") and len(init["sha256"]) == 64
    assert any(k.startswith("distance_networks.") for k in init["random_tensors"])
    assert any(k.startswith("distance_heads.") for k in init["ignored_tensors"])
    assert card["trained_relative_spacing"]["median"] > 0


def test_init_with_mismatched_shapes_exits_2(tiny_scene, tmp_path, capsys):
    first = tmp_path / "first"
    assert main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(first), "--max-steps", "1",
                 "--quiet", "--export-on-stop"]) == 0
    capsys.readouterr()
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(tmp_path / "b"),
                 "--set", "model.feature_channels=[16, 8, 4]", "--init", str(first / "model.safetensors"),
                 "--max-steps", "1", "--quiet"])
    assert code == 2
    assert "has shape" in _one_error_line(capsys)


def test_second_run_on_the_same_out_is_refused_without_resume_or_overwrite(tiny_scene, tmp_path, capsys):
    run = tmp_path / "run"
    common = ["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(run), "--quiet"]
    base = [*common, "--max-steps", "1", "--set", "model.num_hypotheses=[8, 4, 2]"]
    assert main([*base, "--export-on-stop"]) == 0
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    assert main(base) == 2
    err = _one_error_line(capsys)
    assert str(run) in err and "checkpoint.safetensors" in err and "--overwrite" in err
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before  # nothing replaced
    assert main([*common, "--resume", "--overwrite"]) == 2
    assert "--overwrite" in _one_error_line(capsys)
    # --overwrite starts afresh: a run stopped without export leaves no stale weights of the first run behind
    assert main([*base, "--overwrite"]) == 0
    assert (run / "checkpoint.safetensors").is_file()
    assert not (run / "model.safetensors").exists() and not (run / "card.json").exists()
