"""bench.viewer_session reads the markdown of the messages the installed viser sends (bench.commands and
bench.large_view wait for the point-count line through it)."""

from __future__ import annotations

from types import SimpleNamespace

from viser import _messages

from bench.viewer_session import markdown_text


def test_markdown_text_reads_this_visers_markdown_messages():
    field = next(f for f in _messages.GuiMarkdownProps.__dataclass_fields__ if "markdown" in f)
    created = SimpleNamespace(type="GuiMarkdownMessage", fields={"props": {field: "12 of 20 points pass fusion"}})
    updated = SimpleNamespace(type="GuiUpdateMessage", fields={"updates": {field: "lowest AbsRel at θ = 0.3"}})
    assert markdown_text(created) == "12 of 20 points pass fusion"
    assert markdown_text(updated) == "lowest AbsRel at θ = 0.3"
    assert markdown_text(SimpleNamespace(type="PointCloudMessage", fields={})) == ""
