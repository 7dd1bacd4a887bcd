"""The parameter panel (imgui-bundle, drawn with moderngl) in real windows under Xvfb: it is in
the screenshot when shown and gone when hidden; scripted clicks and drags on its widgets change
the state and the picture, never the camera; a drag beside it still orbits."""

from __future__ import annotations

import numpy as np
import pytest

from shaderkit.errors import UsageError
from shaderkit.renderer.viewer.app import KEY_NAMES
from shaderkit.renderer.viewer.script import parse_script
from tests.renderer.test_viewer import _png, _view, display  # noqa: F401 - a fixture

SIZE = ("--size", "640x400")   # the panel is 300 px wide: room for the terrain beside it


def test_script_clicks_name_their_pixel():
    [event] = parse_script([{"frame": 3, "click": [12, 34.5], "button": "right"}], KEY_NAMES)
    assert (event.kind, event.frame, event.at, event.button) == ("click", 3, (12.0, 34.5), "right")
    with pytest.raises(UsageError, match="a click names its pixel"):
        parse_script([{"frame": 3, "click": [1, 2], "at": [1, 2]}], KEY_NAMES)
    with pytest.raises(UsageError, match=r"want \[x, y\]"):
        parse_script([{"frame": 3, "click": 5}], KEY_NAMES)


def _box(rect):
    x, y, w, h = (round(v) for v in rect)
    return slice(y, y + h), slice(x, x + w)


def _centre(rect, fx=0.5):
    x, y, w, h = rect
    return [x + w * fx, y + h / 2]


@pytest.mark.slow
def test_the_panel_draws_when_shown_and_leaves_no_trace_when_hidden(display, tmp_path, gl_context):  # noqa: F811
    _, shown = _view(display, tmp_path, *SIZE, "--panel", "--frames", "3",
                     "--screenshot", str(tmp_path / "shown.png"))
    _view(display, tmp_path, *SIZE, "--frames", "3", "--screenshot", str(tmp_path / "plain.png"))
    _view(display, tmp_path, *SIZE, "--panel", "--frames", "3", "--screenshot", str(tmp_path / "hidden.png"),
          script=[{"frame": 1, "key": "Tab"}])
    with_panel, plain, hidden = (_png(tmp_path / f"{n}.png") for n in ("shown", "plain", "hidden"))
    rects = shown["panel"]["rects"]
    assert shown["panel"]["visible"] and set(rects) >= {"time", "day", "ssao", "shadows", "height_lines",
                                                         "quality", "overlay"}
    window = shown["panel"]["window"]
    x, y, w, h = window
    assert 600 <= x + w <= 640 and y < 20 and w == 300 and 150 < h < 400, window
    inside = np.zeros(plain.shape[:2], bool)
    inside[_box(window)] = True
    changed = np.any(with_panel != plain, axis=-1)
    assert changed[inside].mean() > 0.9, "the panel covers its window"
    assert changed[~inside].mean() < 0.001, "and nothing else"
    panel = with_panel[inside]
    assert np.mean(panel.max(axis=-1) < 70) > 0.5, "imgui's dark window background"
    assert np.mean(panel.min(axis=-1) > 180) > 0.01, "light text on it"
    assert np.array_equal(hidden, plain), "Tab hid it: the picture is the plain one"


@pytest.mark.slow
def test_clicks_and_drags_on_the_panel_change_the_picture_not_the_camera(display, tmp_path, gl_context):  # noqa: F811
    # where the widgets are, and where the overlay list opens (the layout is deterministic)
    _, first = _view(display, tmp_path, *SIZE, "--panel", "--frames", "4")
    rects = first["panel"]["rects"]
    _, opened = _view(display, tmp_path, *SIZE, "--panel", "--frames", "4",
                      script=[{"frame": 2, "click": _centre(rects["overlay"])}])
    item = opened["panel"]["rects"]["overlay:normals"]
    assert item[1] > rects["overlay"][1], "the list opens below the combo"

    time_box = rects["time"]
    script = [{"frame": 1, "key": "P"},
              {"frame": 2, "click": _centre(rects["overlay"])}, {"frame": 4, "click": _centre(item)},
              {"frame": 6, "key": "P"},
              {"frame": 7, "drag": [time_box[2] * 0.5, 0], "at": _centre(time_box, 0.2)},
              {"frame": 9, "key": "P"},
              {"frame": 10, "drag": [60, 0], "at": [100, 300]},   # beside the panel: the camera orbits
              {"frame": 12, "key": "P"}]
    _, report = _view(display, tmp_path, *SIZE, "--panel", "--frames", "13", script=script)
    before, overlay, later, orbited = (_png(tmp_path / f"view-{n:03d}.png") for n in range(1, 5))
    terrain = (slice(0, 400), slice(0, 320))   # left of the panel
    assert report["overlay"] == 1, "the combo chose 'normals'"
    assert np.mean(np.any(before[terrain] != overlay[terrain], axis=-1)) > 0.5, "the overlay shows"
    start = first["state"]["minutes"]
    # clicked at 20 % of the slider (0..1439 minutes), dragged to 70 %: the time follows the cursor
    assert abs(report["state"]["minutes"] - 0.7 * 1439) < 40 and start != report["state"]["minutes"], \
        (start, report["state"])
    assert np.mean(np.any(overlay[terrain] != later[terrain], axis=-1)) > 0.3, "the sun moved"
    cams = np.array(report["frame_cameras"])
    assert np.all(cams[:10] == cams[0]), "no click or drag on the panel moved the camera"
    assert np.linalg.norm(cams[-1] - cams[0]) > 1.0, "the drag beside it did"
    assert np.mean(np.any(later[terrain] != orbited[terrain], axis=-1)) > 0.2
    compiles = [e["frame"] for e in report["events"] if e["kind"] == "compile"]
    assert compiles == [0, 4], f"the overlay's variant compiled once, on first use: {compiles}"
