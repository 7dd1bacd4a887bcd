"""``render --url QUERY`` (URL scene state applied to a render) and ``render --date``."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from .pipeline_support import default_camera

DEFAULT_CONFIG = "AAABEHjas__AAAb26PQFKP2ocrkDkN6PRsOAPS79D_DTcP0_ILQDB6q4gwOqeXDxpAOo-nGYiwUwovEVoGIo4gDYChwa"


def _config_query(**changes) -> str:
    from shaderkit.renderer.scene.urlstate import default_config, encode_config

    return "config=" + encode_config({**default_config(), **changes})


def test_points_make_a_free_camera_at_true_metres():
    from shaderkit.renderer.scene.render_url import apply_url
    from shaderkit.renderer.scene.settings import RenderSettings

    camera, settings, _ = apply_url("https://x/?campos=36.55_-84.3_4000.00&lookat=36.6_-84.2_600",
                                    default_camera(), RenderSettings(), "America/New_York")
    lat, lon, alt = camera.lat_lon_alt()
    assert (lat, lon, alt) == pytest.approx((36.55, -84.3, 4000.0), abs=1e-6)
    assert camera.viewport == default_camera().viewport
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world
    target = lat_lon_alt_to_world(36.6, -84.2, 600.0)
    assert np.allclose(camera.target, target)


def test_campos_alone_keeps_the_view_direction():
    from shaderkit.renderer.scene.render_url import apply_url
    from shaderkit.renderer.scene.settings import RenderSettings

    before = default_camera()
    camera, _, _ = apply_url("campos=36.55_-84.3_4000", before, RenderSettings(), "UTC")
    assert np.allclose(camera.forward, before.forward)


def test_config_fields_become_settings_and_ubo_values():
    from shaderkit.renderer.scene.render_url import apply_url
    from shaderkit.renderer.scene.settings import RenderSettings

    query = _config_query(ssao_enabled=1, overlay_mode=101, phong_enabled=1, height_lines_enabled=1,
                          ssao_falloff_to_value=0.25, amb_light=(1.0, 0.5, 0.5, 0.25))
    _, settings, notes = apply_url(query, default_camera(), RenderSettings(phong=False), "UTC")
    assert settings.ssao and settings.overlay == 101 and settings.phong and settings.height_lines == 1
    conf = settings.shared_config()
    assert conf["ssao_falloff_to_value"] == 0.25 and conf["amb_light"] == (1.0, 0.5, 0.5, 0.25)
    assert notes == ["config applied"]
    _, defaults, _ = apply_url("config=" + DEFAULT_CONFIG, default_camera(), RenderSettings(), "UTC")
    assert not defaults.phong and defaults.overlay == 0  # the original's UBO defaults


def test_date_sets_the_sun_in_the_scene_zone_and_quality():
    from shaderkit.renderer.scene.render_url import apply_url
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.scene.sun import sun_position

    camera = default_camera()
    _, settings, notes = apply_url("date=2023-06-20T18%3A00%3A00&quality=2", camera, RenderSettings(),
                                   "America/New_York")
    lat, lon, _ = camera.lat_lon_alt()
    expected = sun_position("2023-06-20T18:00:00", lat, lon, tz="America/New_York").sun_light_dir()
    assert np.allclose(settings.sun_light_dir, expected)
    assert settings.quality == 2.0 and "America/New_York" in notes[0]


@pytest.mark.parametrize("query, key", [
    ("campos=abc", "campos"), ("date=yesterday", "date"), ("quality=-1", "quality"),
    ("config=%%%", "config"), ("foo=1", "query"), ("campos=1_2_3&campos=1_2_3", "campos"), ("  ", "query"),
    ("quality=100", "quality"),
])
def test_malformed_urls_are_usage_errors(query, key):
    from shaderkit.renderer.scene.render_url import apply_url
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.scene.urlstate import UrlStateError

    with pytest.raises(UrlStateError) as err:
        apply_url(query, default_camera(), RenderSettings(), "UTC")
    assert err.value.key == key or key in str(err.value)


def test_render_cli_bad_url_exits_2(tmp_path, capsys, jacksboro):
    from shaderkit.cli.render import main as render_main

    out = tmp_path / "x.png"
    assert render_main(["--size", "32x18", "--url", "campos=1_2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "campos" in err and "Traceback" not in err
    assert not out.exists()


def _render(tmp_path, name, *extra) -> np.ndarray:
    from shaderkit.cli.render import main as render_main

    out = tmp_path / f"{name}.png"
    assert render_main(["--size", "96x54", "--out", str(out), "--attribution", " ", *extra]) == 0
    return np.asarray(Image.open(out).convert("RGB")).astype(int)


def test_render_url_and_date_change_the_image(tmp_path, capsys, jacksboro):
    plain = _render(tmp_path, "plain")
    morning = _render(tmp_path, "morning", "--date", "2023-06-20T08:00:00")
    evening = _render(tmp_path, "evening", "--date", "2023-06-20T19:00:00")
    url_evening = _render(tmp_path, "url", "--url", "date=2023-06-20T19%3A00%3A00")
    err = capsys.readouterr().err
    assert "sun at 2023-06-20T08:00:00-04:00" in err  # the preset's zone
    assert np.abs(morning - evening).mean() > 1.0
    assert np.abs(plain - morning).mean() > 1.0
    assert np.array_equal(url_evening, evening)
    moved = _render(tmp_path, "moved", "--url", "campos=36.55_-84.3_4000&lookat=36.6_-84.2_600")
    assert np.abs(moved - plain).mean() > 5.0


def test_date_reaches_shared_config(jacksboro):
    """--date lands in shared_config.sun_light_dir (what the shaders read); no argparse needed."""
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings

    dirs = []
    for date in ("2023-06-20T08:00:00", "2023-06-20T19:00:00"):
        _, _, _, settings = build_scene(RenderSettings(), SceneRequest(date=date, size=(32, 18)))
        dirs.append(np.asarray(settings.shared_config()["sun_light_dir"]))
    assert dirs[0][2] < 0 and dirs[1][2] < 0 and not np.allclose(dirs[0], dirs[1], atol=0.1)
