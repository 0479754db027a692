"""Plotly figures of the workbench: P and S at a pixel over the hypotheses of every stage, volume slices, and the
θ sweep of a view (AbsRel per region against θ)."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ramvsnet.regions import REGIONS
from workbench.recording.layout import OCCLUDED_COLOUR
from workbench.viewer.state import PixelCurve, ThetaSweep, VolumeSlice

__all__ = ["curves_figure", "slice_figure", "theta_sweep_figure"]

_STAGE_COLORS = ("#1f77b4", "#2ca02c", "#d62728", "#9467bd")


def curves_figure(curves: list[PixelCurve], gt_depth: float | None, theta: float, title: str = "") -> go.Figure:
    """P (top) and S (bottom) over hypothesis depth, one line per stage; GT depth and θ-fused depth as vertical
    lines; the band |S| ≤ θ shaded in the S panel. Curves without S (a run without distance volumes) give the P
    panel alone, without a θ band."""
    has_sdf = not curves or any(curve.sdf is not None for curve in curves)
    rows = 2 if has_sdf else 1
    fig = make_subplots(rows=rows, cols=1, shared_xaxes=True, vertical_spacing=0.08,
                        subplot_titles=("probability P", "signed distance S")[:rows])
    for curve in curves:
        color = _STAGE_COLORS[(curve.stage - 1) % len(_STAGE_COLORS)]
        name = f"stage {curve.stage}"
        fig.add_trace(go.Scatter(x=curve.hypotheses, y=curve.prob, mode="lines+markers", name=name,
                                 line=dict(color=color), legendgroup=name), row=1, col=1)
        if curve.sdf is not None:
            fig.add_trace(go.Scatter(x=curve.hypotheses, y=curve.sdf, mode="lines+markers", name=name,
                                     line=dict(color=color), legendgroup=name, showlegend=False), row=2, col=1)
    if has_sdf:
        fig.add_hrect(y0=-theta, y1=theta, fillcolor="orange", opacity=0.2, line_width=0, row=2, col=1)
    if gt_depth is not None:
        fig.add_vline(x=gt_depth, line=dict(color="black", dash="dash"), annotation_text="GT")
    if curves:
        fig.add_vline(x=curves[-1].depth, line=dict(color=_STAGE_COLORS[(curves[-1].stage - 1) % 4], dash="dot"),
                      annotation_text="pred")
    if has_sdf:
        fig.update_yaxes(range=[-1.05, 1.05], row=2, col=1)
    fig.update_xaxes(title_text="depth (scene units)", row=rows, col=1)
    fig.update_layout(title=title or None, height=420 if has_sdf else 280, margin=dict(l=40, r=10, t=40, b=40),
                      legend=dict(orientation="h", y=-0.2))
    return fig


def slice_figure(volume_slice: VolumeSlice, title: str = "") -> go.Figure:
    """P and S as images over pixel (x) × hypothesis index (y), the GT (dashed) and θ-fused (solid) depth drawn
    across as fractional plane indices."""
    panels = [("P", volume_slice.prob, "Viridis", 0.0, None)]
    if volume_slice.sdf is not None:
        panels.append(("S", volume_slice.sdf, "RdBu", -1.0, 1.0))
    fig = make_subplots(rows=len(panels), cols=1, shared_xaxes=True, vertical_spacing=0.1,
                        subplot_titles=[p[0] for p in panels])
    x = np.arange(volume_slice.prob.shape[1])
    for row, (_, values, scale, zmin, zmax) in enumerate(panels, start=1):
        fig.add_trace(go.Heatmap(z=values, x=x, colorscale=scale, zmin=zmin, zmax=zmax, showscale=False),
                      row=row, col=1)
        fig.add_trace(go.Scatter(x=x, y=volume_slice.depth_index, mode="lines", name="pred",
                                 line=dict(color="white"), showlegend=row == 1), row=row, col=1)
        if volume_slice.gt_index is not None:
            fig.add_trace(go.Scatter(x=x, y=volume_slice.gt_index, mode="lines", name="GT",
                                     line=dict(color="black", dash="dash"), showlegend=row == 1), row=row, col=1)
        fig.update_yaxes(title_text="plane", row=row, col=1)
    fig.update_xaxes(title_text="column" if volume_slice.axis == "row" else "row", row=len(panels), col=1)
    fig.update_layout(title=title or None, height=420, margin=dict(l=40, r=10, t=40, b=40))
    return fig


def _region_color(name: str) -> str:
    """Plotly colour of a region of :data:`ramvsnet.regions.REGIONS` ("all": black; "occluded": the recordings'
    occlusion colour)."""
    for region in REGIONS:
        if region.name == name:
            return "rgb({}, {}, {})".format(*region.colour)
    if name == "occluded":
        return "rgb({}, {}, {})".format(*OCCLUDED_COLOUR)
    return "black"


def theta_sweep_figure(sweep: ThetaSweep | None, theta: float, at_theta: dict[str, float] | None,
                       title: str = "") -> go.Figure:
    """AbsRel per region (one line each, "all" in black, the regions in their viewer colours) against θ, with a
    vertical line and one marker per region at the current ``theta`` (``at_theta``: AbsRel per region there;
    :func:`move_theta_marker` moves them without rebuilding the figure). An empty figure saying why when ``sweep``
    is None."""
    fig = go.Figure()
    if sweep is None:
        fig.update_layout(title="θ sweep: needs GT depth and distance volumes", height=200)
        return fig
    for name, values in sweep.abs_rel.items():
        color = _region_color(name)
        fig.add_trace(go.Scatter(x=sweep.thetas, y=values, mode="lines+markers", name=f"{name} ({sweep.pixels[name]} "
                                 "px)", line=dict(color=color, width=3 if name == "all" else 2),
                                 marker=dict(size=4), legendgroup=name))
    for name in sweep.abs_rel:
        fig.add_trace(go.Scatter(x=[theta], y=[float("nan")], mode="markers", name=f"at θ: {name}",
                                 marker=dict(color=_region_color(name), size=11, symbol="diamond",
                                             line=dict(color="white", width=1)), legendgroup=name, showlegend=False))
    fig.add_shape(type="line", x0=theta, x1=theta, y0=0.0, y1=1.0, yref="paper",
                  line=dict(color="black", dash="dot"))
    fig.update_xaxes(title_text="θ", range=[0.0, 1.02])
    fig.update_yaxes(title_text="AbsRel", rangemode="tozero")
    fig.update_layout(height=340, margin=dict(l=50, r=10, t=40, b=40), legend=dict(orientation="h", y=-0.25))
    move_theta_marker(fig, theta, at_theta, title)
    return fig


def move_theta_marker(fig: go.Figure, theta: float, at_theta: dict[str, float] | None, title: str = "") -> None:
    """Move the current-θ line and markers of a :func:`theta_sweep_figure` in place (``at_theta`` as there)."""
    if not fig.layout.shapes:
        return
    for trace in fig.data:
        if trace.name.startswith("at θ: "):
            name = trace.name.removeprefix("at θ: ")
            trace.x = [theta]
            trace.y = [float("nan") if at_theta is None else at_theta.get(name, float("nan"))]
    fig.layout.shapes[0].update(x0=theta, x1=theta)
    fig.update_layout(title=f"{title + ', ' if title else ''}θ = {theta:.2f}")
