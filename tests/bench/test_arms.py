"""bench.arms on a tiny scene: an arm paired with itself changes nothing, another model does, scores are cached by
the file's digest, and malformed arms are one-line InputErrors."""

from __future__ import annotations

import json

import pytest

from bench import arms as bench_arms
from bench.ablation import HeldOutSet
from ramvsnet.errors import InputError
from ramvsnet.inference.bundled import bundled_weights
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.scene_writer import generate_scenes


@pytest.fixture(scope="module")
def tiny_sets(tmp_path_factory) -> dict[str, HeldOutSet]:
    root = tmp_path_factory.mktemp("arms") / "tiny"
    scenes = generate_scenes(root, SynthConfig(views=3, height=64, width=96, seed=9300, lightings=1), 1)
    return {"tiny": HeldOutSet(tuple(scenes), 3)}


def test_paired_changes_against_the_same_seed(tmp_path, tiny_sets, monkeypatch, capsys):
    ra, cas = bundled_weights("ramvsnet"), bundled_weights("casmvsnet")
    arms = [bench_arms.Arm("ra", (ra,)), bench_arms.Arm("ra_again", (ra,)), bench_arms.Arm("cas", (cas,))]
    result = bench_arms.run(arms, work=tmp_path, sets=tiny_sets)
    assert result["sets"] == ["tiny"]
    runs = {name: [r["scores"] for r in rs] for name, rs in result["arms"].items()}
    assert set(runs["ra"][0]["tiny"]) == set(bench_arms.METRICS)
    assert bench_arms.paired_changes(runs["ra"], runs["ra_again"], "tiny", "all") == [0.0]
    assert bench_arms.paired_changes(runs["ra"], runs["cas"], "tiny", "all") != [0.0]
    table = bench_arms.markdown(arms, runs, ["tiny"])
    assert "| tiny | all |" in table and "+0.0 %" in table and "| tiny | occluded |" in table
    assert table.splitlines()[0] == ("| set | metric | ra (per seed) | ra_again: change per seed | mean | "
                                     "cas: change per seed | mean |")
    alone = bench_arms.markdown(arms[:1], {"ra": runs["ra"]}, ["tiny"]).splitlines()
    assert alone[0] == "| set | metric | ra (per seed) |" and alone[1] == "|---|---|---|"
    assert not any(p.name.startswith("runs-") for p in tmp_path.iterdir())  # run folders removed once scored
    digest = result["arms"]["ra"][0]["sha256"]
    cached = json.loads((tmp_path / "scores" / f"{digest}.v{bench_arms.SCORE_VERSION}.json").read_text())
    assert cached["tiny"] == runs["ra"][0]["tiny"]

    def no_inference(*args, **kwargs):
        raise AssertionError("scored again although cached")

    monkeypatch.setattr(bench_arms, "score_weights", no_inference)
    again = bench_arms.run(arms[:1], work=tmp_path, sets=tiny_sets)
    assert again["arms"]["ra"][0]["scores"] == runs["ra"][0]


def test_arm_options_reach_infer_and_are_cached_apart(tmp_path, tiny_sets, monkeypatch):
    ra = bundled_weights("ramvsnet")
    arm = bench_arms.parse_arm(f"up=  {ra};upscale=2")
    assert arm.weights == (ra,) and arm.options == (("upscale", 2),) and arm.tag == ".upscale2"
    seen = []
    real = bench_arms.infer_scenes

    def spy(*args, **kwargs):
        seen.append(kwargs.get("upscale"))
        return real(*args, **kwargs)

    monkeypatch.setattr(bench_arms, "infer_scenes", spy)
    result = bench_arms.run([bench_arms.Arm("ra", (ra,)), arm], work=tmp_path, sets=tiny_sets)
    assert seen == [None, 2]
    assert result["arms"]["up"][0]["options"] == {"upscale": 2}
    digest = result["arms"]["ra"][0]["sha256"]
    assert {p.name for p in (tmp_path / "scores").iterdir()} == {
        f"{digest}.v{bench_arms.SCORE_VERSION}.json", f"{digest}.upscale2.v{bench_arms.SCORE_VERSION}.json"}
    edges = bench_arms.parse_arm(f"e={ra};upscale_at=edges;upscale=2")
    assert edges.options == (("upscale", 2), ("upscale_at", "edges")) and edges.tag == ".upscale2.upscale_atedges"
    for text in (f"a={ra};size=2", f"a={ra};upscale=two", f"a={ra};upscale"):
        with pytest.raises(InputError):
            bench_arms.parse_arm(text)


def test_bad_arms_are_one_line_errors(tmp_path, capsys):
    with pytest.raises(InputError, match="expects NAME=WEIGHTS"):
        bench_arms.parse_arm("no_files")
    with pytest.raises(InputError, match="no such weights file"):
        bench_arms.parse_arm(f"a={tmp_path / 'missing.safetensors'}")
    ra = bundled_weights("ramvsnet")
    with pytest.raises(InputError, match="as many weights files"):
        bench_arms.run([bench_arms.Arm("a", (ra, ra)), bench_arms.Arm("b", (ra,))], sets={})
    assert bench_arms.main(["--arm", "broken"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("python -m bench.arms: error: --arm") and "\n" not in err


def test_dtu_sets_fix_the_planes_and_spread_the_references(tmp_path):
    from bench import plane_counts

    size = plane_counts.SizeSet(64, 96, scenes=1, views=4, seed=9100, references=2)
    sets = bench_arms.dtu_sets(tmp_path, ("dtu_64x96",), sizes={"dtu_64x96": size})
    held = sets["dtu_64x96"]
    assert len(held.scenes) == 1 and held.views == plane_counts.NUM_VIEWS
    assert held.extra["views"] == (0, 2)
    trained = plane_counts.trained_planes("ramvsnet")
    assert held.extra["planes"][0] >= trained[0] and held.extra["planes"][1:] == trained[1:]
    assert held.extra["planes"] == plane_counts.rule_planes(held.scenes[0], "ramvsnet")
    written = held.scenes[0].stat().st_mtime_ns
    again = bench_arms.dtu_sets(tmp_path, ("dtu_64x96",), sizes={"dtu_64x96": size})
    assert again["dtu_64x96"] == held and held.scenes[0].stat().st_mtime_ns == written  # kept, not rendered again
    scores = bench_arms.score_weights(bundled_weights("ramvsnet"), sets, tmp_path)
    assert {"all", "median_ae", "median_ae_unoccluded"} <= set(scores["dtu_64x96"])


def test_the_dtu_sets_are_plane_counts_sizes():
    assert set(bench_arms.DTU_SETS) == {"dtu_512x640", "dtu_864x1152"}
    assert set(bench_arms.ARM_SETS) >= set(bench_arms.HELD_OUT_SETS) | set(bench_arms.DTU_SETS)


def test_the_colmap_capture_is_scored_against_its_sfm_points(tmp_path, monkeypatch):
    from bench import colmap_capture

    made, full_size = [], colmap_capture.capture_scene

    def tiny_capture(work, height, width, seed):
        made.append((height, width, seed))
        return full_size(work, views=4, height=height, width=width, seed=seed)

    monkeypatch.setattr(colmap_capture, "capture_scene", tiny_capture)
    monkeypatch.setattr(bench_arms, "CAPTURE_SETS", {"colmap_capture": ((64, 96), (9400,)),
                                                      "two": ((64, 96), (9401, 9402))})
    held = bench_arms.capture_set(tmp_path)
    assert held.sfm and held.views == 5 and (held.scenes[0] / "sfm").is_dir()
    assert bench_arms.capture_set(tmp_path) == held and made == [(64, 96, 9400)]  # imported once, then kept
    two = bench_arms.capture_set(tmp_path, "two")
    assert len(two.scenes) == 2 and made[1:] == [(64, 96, 9401), (64, 96, 9402)]
    ra, cas = bundled_weights("ramvsnet"), bundled_weights("casmvsnet")
    arms = [bench_arms.Arm("ra", (ra,)), bench_arms.Arm("cas", (cas,))]
    result = bench_arms.run(arms, work=tmp_path, sets={"capture": held})
    runs = {name: [r["scores"] for r in rs] for name, rs in result["arms"].items()}
    assert set(runs["ra"][0]["capture"]) == set(bench_arms.SFM_METRICS)
    assert 0 < runs["ra"][0]["capture"]["median_rel"] < 0.5 and 0 <= runs["ra"][0]["capture"]["within_1pct"] <= 1
    assert runs["ra"][0]["capture"] != runs["cas"][0]["capture"]
    table = bench_arms.markdown(arms, runs, ["capture"])
    assert "| capture | median_rel |" in table and "| capture | within_1pct |" in table
    assert "| capture | boundary |" not in table
    assert two.scenes[0].name == two.scenes[1].name  # both imported as .../scene: their runs must not collide
    ra_runs = bench_arms.infer_scenes(two.scenes, tmp_path, "pool", weights=ra, num_views=5)
    assert len(set(ra_runs)) == 2
    pooled = colmap_capture.pooled_sfm_scores(zip(ra_runs, two.scenes))
    alone = [colmap_capture.sfm_scores(run, scene) for run, scene in zip(ra_runs, two.scenes)]
    assert alone[0]["abs_rel"] != alone[1]["abs_rel"]
    assert pooled["points"] == sum(a["points"] for a in alone) > 0
    assert min(a["abs_rel"] for a in alone) <= pooled["abs_rel"] <= max(a["abs_rel"] for a in alone)
    scored = bench_arms.run(arms[:1], work=tmp_path, sets={"two": two})["arms"]["ra"][0]["scores"]["two"]
    assert scored["all"] == pytest.approx(pooled["abs_rel"]) and scored["median_rel"] == pytest.approx(
        pooled["median_rel"])
