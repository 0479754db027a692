"""The training loss: known answers, masking, gradients and the distance switch."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from ramvsnet.data.batch import MVSBatch
from ramvsnet.models.outputs import MVSOutput, StageOutput
from ramvsnet.supervision.losses import LossConfig, distance_target, masked_l1, mvs_loss
from ramvsnet.supervision.targets import stage_target

B, H, W = 2, 16, 20
PLANES = (8, 6, 4)
STRIDES = (4, 2, 1)


def make_batch(empty_mask: bool = False) -> MVSBatch:
    g = torch.Generator().manual_seed(3)
    depth = 100 + 5 * torch.rand(B, H, W, generator=g)
    mask = torch.rand(B, H, W, generator=g) > 0.25
    if empty_mask:
        mask[:] = False
    depth[~mask] = float("nan")  # must never leak into the loss or its gradient
    k = torch.tensor([[40.0, 0.0, 9.5], [0.0, 40.0, 7.5], [0.0, 0.0, 1.0]]).repeat(B, 3, 1, 1)
    return MVSBatch(images=torch.rand(B, 3, 3, H, W), intrinsics=k, extrinsics=torch.eye(4).repeat(B, 3, 1, 1),
                    depth_min=torch.full((B,), 90.0), depth_max=torch.full((B,), 110.0), depth_gt=depth,
                    mask=mask)


def make_output(batch: MVSBatch, with_distance: bool = True, exact: bool = False):
    """A fake cascade: depth = Σ softmax(logits)·hyp, distance = tanh(raw); returns output and the leaves."""
    leaves, stages = [], []
    for i, (d, s) in enumerate(zip(PLANES, STRIDES)):
        hs, ws = H // s, W // s
        interval = torch.full((B,), 0.5 * s)
        gt = stage_target(batch.depth_gt, batch.mask, batch.intrinsics[:, 0], (hs, ws)).depth
        centre = torch.where(gt > 0, gt, torch.full_like(gt, 100.0))
        offsets = (torch.arange(d) - d / 2 + 0.3) * interval[0]
        hyp = centre.unsqueeze(1) + offsets.view(1, d, 1, 1)
        logits = torch.randn(B, d, hs, ws, requires_grad=True)
        raw = torch.randn(B, d, hs, ws, requires_grad=True)
        prob = logits.softmax(1)
        depth = (prob * hyp).sum(1)
        distance = torch.tanh(raw) if with_distance else None
        stage = StageOutput(depth=depth, depth_expectation=depth, confidence=prob.amax(1), prob_volume=prob,
                            distance_volume=distance, hypotheses=hyp, interval=interval, stage=i + 1)
        if exact:
            target = stage_target(batch.depth_gt, batch.mask, batch.intrinsics[:, 0], (hs, ws))
            sdf, _ = distance_target(stage, target, LossConfig())
            stage.depth = target.depth.clone().requires_grad_(True)
            stage.distance_volume = sdf.clone().requires_grad_(True) if with_distance else None
        stages.append(stage)
        leaves.append((logits, raw))
    return MVSOutput(tuple(stages)), leaves


def test_zero_when_prediction_equals_gt():
    batch = make_batch()
    output, _ = make_output(batch, exact=True)
    loss = mvs_loss(output, batch, LossConfig(), distance_enabled=True)
    assert loss.total.item() == 0.0
    assert all(t.item() == 0 for t in loss.depth) and all(t.item() == 0 for t in loss.distance)


def test_known_answer_and_weights():
    batch = make_batch()
    output, _ = make_output(batch, exact=True)
    for stage in output.stages:
        stage.depth = stage.depth.detach() + 2.0
        stage.distance_volume = stage.distance_volume.detach() - 0.25
    config = LossConfig(stage_weights=(0.5, 1.0, 2.0), distance_weight=0.1, distance_units="tanh")
    loss = mvs_loss(output, batch, config, distance_enabled=True)
    for term in loss.depth:
        torch.testing.assert_close(term, torch.tensor(2.0))
    for term in loss.distance:
        torch.testing.assert_close(term, torch.tensor(0.25))
    torch.testing.assert_close(loss.total, torch.tensor(3.5 * (2.0 + 0.1 * 0.25)))
    torch.testing.assert_close(loss.depth_total + loss.distance_total, loss.total)


def test_distance_in_scene_units_is_tau_times_the_tanh_error():
    """distance_units="scene": each stage's S error enters as τ_s·|S − S*|, τ_s = sdf_scale_planes × spacing."""
    batch = make_batch()
    output, _ = make_output(batch, exact=True)
    for stage in output.stages:
        stage.depth = stage.depth.detach() + 2.0
        stage.distance_volume = stage.distance_volume.detach() - 0.25
    weights = (0.5, 1.0, 2.0)
    config = LossConfig(stage_weights=weights, distance_weight=0.1, distance_units="scene")
    loss = mvs_loss(output, batch, config, distance_enabled=True, sdf_scale_planes=10.0)
    expected = sum(w * (2.0 + 0.1 * 0.25 * 10.0 * float(stage.interval.mean()))
                   for w, stage in zip(weights, output.stages))
    torch.testing.assert_close(loss.total, torch.tensor(expected))
    for term, stage in zip(loss.distance_loss, output.stages):
        torch.testing.assert_close(term, torch.tensor(0.25 * 10.0 * float(stage.interval.mean())))


def test_gradients_reach_probability_and_distance_volumes():
    batch = make_batch()
    output, leaves = make_output(batch)
    loss = mvs_loss(output, batch, LossConfig(), distance_enabled=True)
    loss.total.backward()
    for logits, raw in leaves:
        assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0
        assert torch.isfinite(raw.grad).all() and raw.grad.abs().sum() > 0


def test_masked_pixels_are_ignored():
    batch = make_batch()
    output, leaves = make_output(batch)
    loss = mvs_loss(output, batch, LossConfig(), distance_enabled=True)
    loss.total.backward()
    for (logits, raw), stride in zip(leaves, STRIDES):
        masked = ~batch.mask[:, ::stride, ::stride]
        assert (logits.grad.permute(0, 2, 3, 1)[masked] == 0).all()
        assert (raw.grad.permute(0, 2, 3, 1)[masked] == 0).all()
    # Changing predictions at masked pixels changes nothing.
    changed, _ = make_output(batch)
    for a, b, stride in zip(changed.stages, output.stages, STRIDES):
        keep = batch.mask[:, ::stride, ::stride]
        a.depth = torch.where(keep, b.depth, torch.full_like(b.depth, 1e6)).detach()
        a.distance_volume = torch.where(keep.unsqueeze(1), b.distance_volume, torch.zeros_like(b.distance_volume))
        a.hypotheses = b.hypotheses
    again = mvs_loss(changed, batch, LossConfig(), distance_enabled=True)
    torch.testing.assert_close(again.total, loss.total.detach())


def test_distance_term_off_when_disabled_or_absent():
    batch = make_batch()
    output, leaves = make_output(batch)
    off = mvs_loss(output, batch, LossConfig(), distance_enabled=False)
    assert off.distance is None
    torch.testing.assert_close(off.total, sum(off.depth))
    off.total.backward()
    assert all(raw.grad is None for _, raw in leaves)
    plain, _ = make_output(batch, with_distance=False)
    absent = mvs_loss(plain, batch, LossConfig(), distance_enabled=True)
    assert absent.distance is None
    on = mvs_loss(output, batch, LossConfig(distance_weight=0.1), distance_enabled=True)
    torch.testing.assert_close(on.total, sum(on.depth) + 0.1 * sum(on.distance_loss))


def test_empty_mask_gives_zero_loss_that_backpropagates():
    batch = make_batch(empty_mask=True)
    output, leaves = make_output(batch)
    loss = mvs_loss(output, batch, LossConfig(), distance_enabled=True)
    assert loss.total.item() == 0.0 and loss.total.requires_grad
    loss.total.backward()
    for logits, raw in leaves:
        assert torch.isfinite(logits.grad).all() and torch.isfinite(raw.grad).all()


def test_configuration_mismatches_raise():
    batch = make_batch()
    output, _ = make_output(batch)
    with pytest.raises(ValueError):
        mvs_loss(output, batch, LossConfig(stage_weights=(1.0, 1.0)), distance_enabled=True)
    output.stages[0].distance_volume = None
    with pytest.raises(ValueError):
        mvs_loss(output, batch, LossConfig(), distance_enabled=True)


def test_distance_target_uses_stage_spacing():
    """τ_s = sdf_scale_planes × interval: one spacing in front of a fronto-parallel plane gives tanh(0.1)."""
    depth = torch.full((1, 8, 8), 100.0)
    k = torch.tensor([[[20.0, 0.0, 3.0], [0.0, 20.0, 3.0], [0.0, 0.0, 1.0]]])
    target = stage_target(depth, None, k, (8, 8))
    hyp = torch.full((1, 2, 8, 8), 100.0)
    hyp[:, 0] -= 2.0
    stage = StageOutput(depth=depth, depth_expectation=depth, confidence=depth, prob_volume=hyp,
                        distance_volume=hyp, hypotheses=hyp, interval=torch.tensor([2.0]), stage=1)
    sdf, valid = distance_target(stage, target, LossConfig(), sdf_scale_planes=10.0)
    assert valid.all()
    torch.testing.assert_close(sdf[0, 0, 3, 3], torch.tanh(torch.tensor(0.1)))
    assert (sdf[:, 1].abs() < 1e-5).all()  # on the surface (float32 rounding)


def test_masked_l1_ignores_nan_targets():
    pred = torch.tensor([1.0, 2.0, 3.0], requires_grad=True)
    target = torch.tensor([0.0, float("nan"), 5.0])
    mask = torch.tensor([True, False, True])
    out = masked_l1(pred, target, mask)
    out.backward()
    torch.testing.assert_close(out, torch.tensor(1.5))
    torch.testing.assert_close(pred.grad, torch.tensor([0.5, 0.0, -0.5]))


def test_inverse_depth_weighting_is_the_relative_error_at_the_reference_depth():
    batch = make_batch()
    output, _ = make_output(batch, exact=True)
    for stage in output.stages:  # an error proportional to the GT depth: 2 % everywhere
        stage.depth = (stage.depth.detach() * 1.02).requires_grad_(True)
    plain = mvs_loss(output, batch, LossConfig(), distance_enabled=False)
    weighted = mvs_loss(output, batch, LossConfig(depth_weighting="inverse_depth", reference_depth=700.0),
                        distance_enabled=False)
    torch.testing.assert_close(weighted.total, torch.tensor(3 * 0.02 * 700.0))
    for a, b in zip(plain.depth, weighted.depth):  # the logged terms stay the plain L1 in scene units
        torch.testing.assert_close(a, b)
    assert plain.total.item() == pytest.approx(3 * 0.02 * 102.5, rel=0.03)


def test_inverse_depth_weighting_balances_items_of_different_scale():
    """The same relative error on an item 10x farther costs the same, where the plain L1 costs 10x."""
    batch = make_batch()
    far = dataclasses.replace(batch, depth_gt=batch.depth_gt * 10, depth_min=batch.depth_min * 10,
                              depth_max=batch.depth_max * 10)
    totals = {}
    for name, b in (("near", batch), ("far", far)):
        output, _ = make_output(b, exact=True)
        for stage in output.stages:
            stage.depth = (stage.depth.detach() * 0.99).requires_grad_(True)
        totals[name] = (mvs_loss(output, b, LossConfig(), distance_enabled=False).total,
                        mvs_loss(output, b, LossConfig(depth_weighting="inverse_depth"), distance_enabled=False).total)
    torch.testing.assert_close(totals["far"][0], 10 * totals["near"][0])
    torch.testing.assert_close(totals["far"][1], totals["near"][1])


def test_inverse_depth_weighting_of_the_distance_term_and_its_gradient():
    batch = make_batch()
    output, leaves = make_output(batch)
    config = LossConfig(depth_weighting="inverse_depth", distance_units="tanh")
    loss = mvs_loss(output, batch, config, distance_enabled=True)
    loss.total.backward()
    assert all(torch.isfinite(logits.grad).all() and torch.isfinite(raw.grad).all() for logits, raw in leaves)
    plain = mvs_loss(make_output(batch)[0], batch, LossConfig(distance_units="tanh"), distance_enabled=True)
    # GT near 100 mm, reference 700 mm: the weighted distance terms are about 7x the plain ones
    for stage_loss, stage_plain in zip(loss.distance_loss, loss.distance):
        assert stage_loss.item() == pytest.approx(7.0 * stage_plain.item(), rel=0.06)
    assert plain.distance is not None


def test_reference_depth_is_checked():
    from ramvsnet.errors import InputError
    from ramvsnet.training.config import TrainConfig
    with pytest.raises(InputError, match="loss.reference_depth"):
        TrainConfig(loss={"depth_weighting": "inverse_depth", "reference_depth": 0})
    with pytest.raises(InputError, match="depth_weighting"):
        TrainConfig(loss={"depth_weighting": "inverse"})
