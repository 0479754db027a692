"""Plotly figures of the workbench: P and S at a pixel over the hypotheses of every stage, and volume slices."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from workbench.viewer.state import PixelCurve, VolumeSlice

__all__ = ["curves_figure", "slice_figure"]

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
