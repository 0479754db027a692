"""``ramvsnet record`` writes every view's and stage's volumes, maps, camera and the world, read back from the file."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.inference.run_folder import RunFolder, RunInfo, StageVolumes, read_volumes, write_volumes
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import save_weights
from tests.scene_factory import write_plane_scene
from workbench.recording import TrainingRecorder, layout
from workbench.recording.ground_truth import SceneTruth, on_stage_grid
from workbench.recording.reader import read_component, read_contents, read_tensors
from workbench.recording.recorder import missed_classes, stage_maps

HEIGHT, WIDTH, DEPTH = 70, 90, 600.0
STAGE_SHAPES = [(8, 18, 23), (4, 35, 45), (4, 70, 90)]


@pytest.fixture(scope="module")
def recording_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 3-view run (tiny untrained RA-MVSNet, --save-volumes) of a plane scene with region masks."""
    root = tmp_path_factory.mktemp("recording")
    torch.manual_seed(0)
    weights = save_weights(CascadeMVSNet(ModelConfig.ramvsnet(num_hypotheses=(8, 4, 4))), root / "w.safetensors", {})
    scene = write_plane_scene(root / "scene", num_views=3, height=HEIGHT, width=WIDTH, depth=DEPTH, regions=True)
    assert main(["infer", str(scene), "--out", str(root / "run"), "--weights", str(weights), "--views", "3",
                 "--save-volumes", "--quiet"]) == 0
    return root / "run"


def _depth_image(path: Path, entity: str) -> np.ndarray:
    """Decode the float32 DepthImage at ``entity`` (one row) back to (H, W)."""
    fmt = next(iter(read_component(path, entity, "DepthImage:format").values()))[0]
    buffer = next(iter(read_component(path, entity, "DepthImage:buffer").values()))[0]
    return np.asarray(buffer, dtype=np.uint8).view(np.float32).reshape(fmt["height"], fmt["width"])


def _write_world(run: Path) -> tuple[int, int]:
    import trimesh

    rng = np.random.default_rng(0)
    points = rng.uniform(-50, 50, (200, 3)) + [0, 0, DEPTH]
    trimesh.PointCloud(points, colors=rng.integers(0, 255, (200, 4), dtype=np.uint8)).export(run / "points.ply")
    box = trimesh.creation.box(extents=(40, 40, 40))
    box.export(run / "mesh.ply")
    return len(points), len(box.faces)


def test_record_holds_every_view_and_stage(recording_run: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(recording_run, run_dir)
    num_points, num_faces = _write_world(run_dir)
    out = tmp_path / "run.rrd"
    assert main(["record", str(run_dir), "--out", str(out)]) == 0
    from workbench.replay import rerun_binary

    verify = subprocess.run([str(rerun_binary()), "rrd", "verify", str(out)], capture_output=True, text=True,
                            timeout=60, check=False)
    assert verify.returncode == 0, verify.stderr  # Rerun itself can load and interpret every archetype
    contents = read_contents(out)
    assert contents.application_id == "ramvsnet"
    assert any(e.startswith("/viewport") for e in contents.blueprint_entities)  # a default blueprint is stored
    entities = contents.entities
    annotated = [path for path, entity in entities.items() if any(c.startswith("AnnotationContext")
                                                                  for c in entity.components)]
    assert annotated == [layout.ANNOTATIONS.strip("/")]  # one context, at the root, for every overlay
    run = RunFolder.open(run_dir)
    for view in run.info().view_ids:
        camera = entities[layout.camera(view)]
        assert {"Pinhole:image_from_camera", "Pinhole:resolution", "Transform3D:translation",
                "Transform3D:mat3x3"} <= camera.components
        assert "EncodedImage:blob" in entities[layout.camera_child(view, "image")].components
        for name in ("depth", "gt_depth", "error"):
            assert "DepthImage:buffer" in entities[layout.camera_child(view, name)].components
        assert "Image:buffer" in entities[layout.camera_child(view, "confidence")].components
        for region in ("boundary", "textureless", "occluded"):  # every view of the scene has GT: occlusion too
            assert "SegmentationImage:buffer" in entities[layout.camera_child(view, f"regions/{region}")].components
        for name, component in (("prob", "Tensor:data"), ("sdf", "Tensor:data"), ("depth", "DepthImage:buffer"),
                                ("confidence", "Image:buffer"), ("error", "DepthImage:buffer"),
                                ("missed", "SegmentationImage:buffer")):
            entity = entities[layout.volume(view, name)]
            assert component in entity.components
            assert entity.times == {"stage": [1, 2, 3], "view": [view]}
        stages = run.read_volumes(view)
        for name in ("prob", "sdf"):
            tensors = read_tensors(out, layout.volume(view, name), values=view == 0)
            assert [tensors[s].shape for s in (1, 2, 3)] == STAGE_SHAPES
            assert all(t.dtype == "F16" and t.dim_names == ("hypothesis", "height", "width") for t in tensors.values())
            if view == 0:  # the float16 file values, exactly
                for s, stage in enumerate(stages, start=1):
                    np.testing.assert_array_equal(tensors[s].values.astype(np.float32), getattr(stage, name))
        # S carries its tanh range, so the viewer maps every stage's S to one colour scale
        ranges = read_component(out, layout.volume(view, "sdf"), "Tensor:value_range", "stage")
        assert ranges == {1: [[-1.0, 1.0]], 2: [[-1.0, 1.0]], 3: [[-1.0, 1.0]]}
        assert not read_component(out, layout.volume(view, "prob"), "Tensor:value_range", "stage")
    assert "Points3D:positions" in entities[layout.POINTS].components and entities[layout.POINTS].static
    positions = next(iter(read_component(out, layout.POINTS, "Points3D:positions").values()))
    assert len(positions) == num_points
    triangles = next(iter(read_component(out, layout.MESH, "Mesh3D:triangle_indices").values()))
    assert len(triangles) == num_faces


def test_camera_pose_error_and_stage_maps_are_right(recording_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.rrd"
    assert main(["record", str(recording_run), "--out", str(out), "--only", "1", "2"]) == 0
    run = RunFolder.open(recording_run)
    info = run.info()
    assert set(read_contents(out).entities) >= {layout.camera(1), layout.camera(2)}
    assert layout.camera(0) not in read_contents(out).entities
    for view in (1, 2):
        cam = run.read_cam(view)
        # camera → world: the translation is the camera centre, the rotation R^T (here the identity).
        translation = read_component(out, layout.camera(view), "Transform3D:translation", "view")[view][0]
        np.testing.assert_allclose(translation, cam.camera_center, atol=1e-4)
        k = np.asarray(read_component(out, layout.camera(view), "Pinhole:image_from_camera", "view")[view][0])
        np.testing.assert_allclose(k.reshape(3, 3).T, cam.intrinsic, rtol=1e-6)  # stored column-major
        depth = run.read_depth(view)
        np.testing.assert_allclose(_depth_image(out, layout.camera_child(view, "depth")), depth)
        np.testing.assert_allclose(_depth_image(out, layout.camera_child(view, "error")), np.abs(depth - DEPTH),
                                   rtol=1e-5)
        stages = run.read_volumes(view)
        # the last stage's recomputed θ-fused depth is the run's depth (float16 volumes: rtol 2e-4)
        np.testing.assert_allclose(stage_maps(stages[-1], info.theta).depth, depth, rtol=2e-4)
        # the window-miss overlay of each stage: GT (600 everywhere) outside [d_0, d_{D-1}] of that stage
        buffers = read_component(out, layout.volume(view, "missed"), "SegmentationImage:buffer", "stage")
        formats = read_component(out, layout.volume(view, "missed"), "SegmentationImage:format", "stage")
        for s, stage in enumerate(stages, start=1):
            shape = (formats[s][0]["height"], formats[s][0]["width"])
            logged = np.asarray(buffers[s][0], dtype=np.uint8).reshape(shape)
            hypotheses = stage.hypotheses.astype(np.float64)
            outside = (hypotheses[0] > DEPTH) | (hypotheses[-1] < DEPTH)
            np.testing.assert_array_equal(logged, np.where(outside, layout.MISSED_CLASS, 0))
        coarse = stage_maps(stages[0], info.theta)
        assert coarse.depth.shape == STAGE_SHAPES[0][1:]
        assert np.all((coarse.confidence >= 0) & (coarse.confidence <= 1))


def test_distance_free_run_records_no_sdf(recording_run: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "cas"
    shutil.copytree(recording_run, run_dir)
    run = RunFolder.open(run_dir)
    for view in run.info().view_ids:
        stages = read_volumes(run.volumes_path(view))
        write_volumes(run.volumes_path(view), [StageVolumes(s.prob, None, s.hypotheses) for s in stages])
    out = tmp_path / "cas.rrd"
    assert main(["record", str(run_dir), "--out", str(out)]) == 0
    entities = read_contents(out).entities
    assert layout.volume(0, "prob") in entities and layout.volume(0, "sdf") not in entities
    stage = read_volumes(run.volumes_path(0))[0]
    expected = (stage.prob * stage.hypotheses).sum(0) / stage.prob.sum(0)
    np.testing.assert_allclose(stage_maps(stage, 0.1).depth, expected, rtol=1e-5)


def test_run_without_volumes_says_what_to_rerun(recording_run: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(recording_run, run_dir)
    shutil.rmtree(run_dir / "volumes")
    out = tmp_path / "x.rrd"
    assert main(["record", str(run_dir), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--save-volumes" in err and "ramvsnet infer" in err
    assert not out.exists()


def test_failure_leaves_nothing_and_existing_file_is_kept(recording_run: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(recording_run, run_dir)
    (run_dir / "mesh.ply").write_bytes(b"ply\nformat garbage\n")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "run.rrd"
    assert main(["record", str(run_dir), "--out", str(out)]) == 2
    assert "mesh.ply" in capsys.readouterr().err
    assert list(out_dir.iterdir()) == []  # no half-written file, no temporary left
    out.write_bytes(b"keep")
    assert main(["record", str(recording_run), "--out", str(out)]) == 2  # no --overwrite
    assert out.read_bytes() == b"keep"
    assert main(["record", str(recording_run), "--out", str(out), "--only", "7"]) == 2


def test_ground_truth_is_resized_with_nearest_and_subsampled_per_stage(recording_run: Path) -> None:
    info = RunFolder.open(recording_run).info()
    half = RunInfo(**{**info.__dict__, "size": (35, 45)})
    truth = SceneTruth(half).view(0)
    assert truth.depth.shape == (35, 45) and np.all(truth.depth == DEPTH)
    assert truth.boundary.shape == (35, 45) and truth.boundary.dtype == bool
    gone = SceneTruth(RunInfo(**{**info.__dict__, "scene": str(recording_run / "nowhere")}))
    assert gone.scene is None and "gone" in gone.note
    full = np.arange(HEIGHT * WIDTH, dtype=np.float32).reshape(HEIGHT, WIDTH)
    np.testing.assert_array_equal(on_stage_grid(full, (18, 23)), full[::4, ::4])
    np.testing.assert_array_equal(on_stage_grid(full, (35, 45)), full[::2, ::2])
    assert on_stage_grid(full, (20, 23)) is None


def test_training_recorder_logs_losses_on_step(tmp_path: Path) -> None:
    from ramvsnet.supervision.losses import LossBreakdown

    path = tmp_path / "train.rrd"
    with TrainingRecorder(path) as recorder:
        for step in range(4):
            breakdown = LossBreakdown(total=torch.tensor(10.0 - step),
                                      depth=tuple(torch.tensor(float(step + s)) for s in range(3)), distance=None)
            recorder.log_losses(step, breakdown)
            recorder.log_scalars(step, {"lr": 1e-3})
        assert not path.exists()  # written under a temporary name until closed
    contents = read_contents(path)
    assert {"train/total", "train/depth/stage1", "train/depth/stage3", "train/lr"} <= set(contents.entities)
    assert not any(name.startswith("train/distance") for name in contents.entities)
    assert contents.entities["train/total"].times == {"step": [0, 1, 2, 3]}
    assert contents.blueprint_entities
    totals = read_component(path, "train/total", "Scalars:scalars", "step")
    assert {step: values[0] for step, values in totals.items()} == {0: 10.0, 1: 9.0, 2: 8.0, 3: 7.0}
    aborted = TrainingRecorder(tmp_path / "aborted.rrd")
    aborted.log_losses(0, {"total": 1.0})
    aborted.abort()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train.rrd"]


def test_blueprint_opens_through_the_first_camera_with_translucent_images() -> None:
    from workbench.recording.blueprint import IMAGE_OPACITY_3D, reference_eye, run_blueprint

    class Cam:  # a camera at (10, 0, 0) looking along +z, y down
        extrinsic = np.array([[1.0, 0, 0, -10.0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])

    eye = reference_eye(Cam(), np.full((4, 4), 600.0, np.float32))
    assert eye.position == (10.0, 0.0, 0.0) and eye.look_target == (10.0, 0.0, 600.0) and eye.up == (0.0, -1.0, 0.0)
    blueprint = run_blueprint([0, 1], has_sdf=True, eye=eye)
    world = blueprint.root_container.contents[0]
    assert world.name == "world" and world.properties["EyeControls3D"] is not None
    assert set(world.visualizer_overrides) == {layout.camera_child(0, "image"), layout.camera_child(1, "image")}
    assert 0.0 < IMAGE_OPACITY_3D < 1.0


def test_ground_truth_counts_the_sources_that_hide_each_pixel(tmp_path: Path) -> None:
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.evaluation.visibility import source_visibility
    from tests.pointcloud.sphere_rig import make_rig, write_run, write_sphere_scene

    rig = make_rig(5, 32, 40)
    scene_dir = write_sphere_scene(tmp_path / "scene", rig)
    info = RunFolder.open(write_run(tmp_path / "run", rig, scene=str(scene_dir))).info()
    scene = load_scene_folder(scene_dir)
    truth = SceneTruth(info).view(2)
    sources = [src for src, _ in scene.pairs[2]][: info.num_views - 1]
    expected = source_visibility(rig.depths[2], rig.intrinsics[2], rig.extrinsics[2],
                                 [(rig.depths[s], rig.intrinsics[s], rig.extrinsics[s]) for s in sources])
    assert truth.sources == len(sources) == 4
    np.testing.assert_array_equal(truth.hidden, np.where(expected.seen < 0, -1, expected.hidden))
    assert (truth.hidden > 0).any() and (truth.hidden == -1).any()  # the sphere hides its own far side
    # without GT in one of the sources, there is no occlusion map (the view's own GT stays)
    (scene_dir / "depths" / f"{sources[0]:08d}.pfm").unlink()
    partial = SceneTruth(info).view(2)
    assert partial.depth is not None and partial.hidden is None and partial.sources == 0


def test_missed_marks_gt_outside_the_window_only() -> None:
    """GT below, inside, at the ends of and above a 3-plane window 10–14; no GT (0) is never a miss."""
    hypotheses = np.broadcast_to(np.array([10.0, 12.0, 14.0], np.float32)[:, None, None], (3, 1, 6))
    stage = StageVolumes(prob=np.full((3, 1, 6), 1 / 3, np.float32), sdf=None,
                         hypotheses=np.ascontiguousarray(hypotheses))
    gt = np.array([[9.0, 10.0, 12.5, 14.0, 15.0, 0.0]], np.float32)
    m = layout.MISSED_CLASS
    np.testing.assert_array_equal(missed_classes(stage, gt), [[m, 0, 0, 0, m, 0]])
