"""Latency of the workbench's θ slider at 512×640: from a θ change to the new points at a websocket client.

Method: an in-memory run of 3 views at 512×640 with the paper's cascade (64, 32, 8 planes at 1/4, 1/2, 1 of the
size; random softmax probabilities, random tanh distances, planes 2 units apart around depth 600), served by
:class:`workbench.viewer.app.WorkbenchApp` on 127.0.0.1 with one connected :class:`workbench.viewer.wire.WireClient`
(the Python websocket client speaking viser's protocol, as a browser would). Each repeat sends the θ slider's
``GuiUpdateMessage`` from the client and stops the clock when the client has received and decoded the
``PointCloudMessage`` of ``/cloud/current`` (327,680 float32 points with colours, ~5 MB). That path is: viser
dispatching the update, θ re-fusion of the cached final-stage tensors (:func:`ramvsnet.pointcloud.refusion.
refuse_depth`), back-projection along cached world rays, colouring, queueing and flushing the point cloud, the
loopback transfer and the client's decode. The figure is the median over ``REPEATS`` changes after one warm-up.
``theta_refusion_server_ms_512x640`` and ``theta_points_server_ms_512x640`` split the server's part (medians).
Browser-side upload to WebGL is not included.

``others_refresh_ms_49x512x640``: the same set-up with ``OTHER_VIEWS + 1`` = 49 views and "other views' points" on,
from a colour-mode change at the client to the decoded ``/cloud/others`` message (48 views' stored depth maps
back-projected, coloured and downsampled to the point budget, 100,000 by default), median over ``REPEATS``.
"""

from __future__ import annotations

import json
import statistics
import time

import numpy as np

from ramvsnet.inference.run_folder import StageVolumes
from workbench.viewer.app import WorkbenchApp
from workbench.viewer.run_data import RunData, ViewData
from workbench.viewer.state import RunViewer
from workbench.viewer.wire import WireClient

H, W = 512, 640
PLANES = (64, 32, 8)
REPEATS = 7
OTHER_VIEWS = 48


def _volumes(view_id: int) -> list[StageVolumes]:
    rng = np.random.default_rng(view_id)
    stages = []
    for index, planes in enumerate(PLANES):
        stride = 2 ** (len(PLANES) - 1 - index)
        h, w = H // stride, W // stride
        logits = rng.normal(scale=2.0, size=(planes, h, w)).astype(np.float32)
        prob = np.exp(logits - logits.max(0, keepdims=True))
        prob /= prob.sum(0, keepdims=True)
        sdf = np.tanh(rng.normal(scale=0.5, size=(planes, h, w))).astype(np.float32)
        spacing = 2.0 * stride
        hyp = 600.0 + spacing * (np.arange(planes, dtype=np.float32) - planes / 2)[:, None, None]
        stages.append(StageVolumes(prob, sdf, np.broadcast_to(hyp, (planes, h, w)).astype(np.float32)))
    return stages


def _run_data(count: int = 3) -> RunData:
    k = np.array([[800.0, 0.0, (W - 1) / 2], [0.0, 800.0, (H - 1) / 2], [0.0, 0.0, 1.0]])
    views = []
    rng = np.random.default_rng(0)
    for view_id in range(count):
        extrinsic = np.eye(4)
        extrinsic[0, 3] = -50.0 * view_id
        views.append(ViewData(view_id=view_id, image=rng.integers(0, 255, (H, W, 3), dtype=np.uint8),
                              depth=np.full((H, W), 600.0, np.float32),
                              confidence=rng.random((H, W), dtype=np.float32), intrinsic=k, extrinsic=extrinsic))
    return RunData(name="bench", model="ramvsnet", theta=0.1, views=views, volumes_of=_volumes)


def _timed_update(client: WireClient, uuid: str, value: object, cloud: str, timeout: float) -> float:
    """ms from sending a GUI value to the client's decoding of the point cloud ``cloud``."""
    start = time.perf_counter()
    client.send("GuiUpdateMessage", uuid=uuid, updates={"value": value})
    arrived = client.wait_for(lambda m: m.type == "PointCloudMessage" and m.fields["name"] == cloud, timeout)
    if arrived is None:
        raise RuntimeError(f"no {cloud} point-cloud update reached the client")
    return 1e3 * (arrived.received - start)


def run() -> dict[str, float]:
    app = WorkbenchApp([RunViewer(_run_data())], port=0)
    try:
        client = WireClient(f"ws://127.0.0.1:{app.port}")
        client.receive(2.0)
        slider = [m for m in client.messages if m.type == "GuiSliderMessage"
                  and m.fields["props"]["label"].startswith("θ")][-1].fields["uuid"]
        latencies, refuse, points = [], [], []
        for repeat, theta in enumerate([0.5] + list(np.linspace(0.05, 0.95, REPEATS))):
            client.receive(0.3)  # drain the rest of the previous update (depth image, curves, slices)
            elapsed = _timed_update(client, slider, round(float(theta), 2), "/cloud/current", 30.0)
            if repeat:
                latencies.append(elapsed)
                refuse.append(app.timings_ms["refuse_ms"])
                points.append(app.timings_ms["points_ms"])
        client.close()
    finally:
        app.stop()
    return {"theta_latency_ms_512x640": statistics.median(latencies),
            "theta_refusion_server_ms_512x640": statistics.median(refuse),
            "theta_points_server_ms_512x640": statistics.median(points),
            "others_refresh_ms_49x512x640": _others_latency()}


def _others_latency() -> float:
    """Median ms from a colour change to the decoded other-views layer, 49 views of 512×640."""
    app = WorkbenchApp([RunViewer(_run_data(OTHER_VIEWS + 1))], port=0)
    try:
        client = WireClient(f"ws://127.0.0.1:{app.port}")
        client.receive(3.0)
        dropdown = [m for m in client.messages if m.type == "GuiDropdownMessage"
                    and m.fields["props"]["label"] == "colour"][-1]
        options = list(dropdown.fields["props"]["options"])
        latencies = []
        for repeat in range(REPEATS + 1):
            client.receive(0.5)
            elapsed = _timed_update(client, dropdown.fields["uuid"], options[(repeat + 1) % len(options)],
                                    "/cloud/others", 60.0)
            if repeat:
                latencies.append(elapsed)
        client.close()
    finally:
        app.stop()
    return statistics.median(latencies)


if __name__ == "__main__":
    print(json.dumps(run()))
