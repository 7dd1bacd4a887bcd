"""``render``: bad input fails early with clear text (no GL needed); a real run writes the PNG
with the attribution, in a subprocess (its own GL context, as the command has)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shaderkit.cli.render import main as render_main
from shaderkit.cli.render import parse_size
from shaderkit.errors import UsageError
from shaderkit.renderer.contact_sheet import EMBEDDED_ELEVATION, annotate, attribution_lines
from shaderkit.renderer.scene.settings import OVERLAYS, RenderSettings, parse_overlay

PROJECT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("text", ["0x0", "0x90", "100000x100", "160x100000"])
def test_size_out_of_range_is_a_usage_error(text):
    with pytest.raises(UsageError, match=r"width and height must be 1\.\.8192 pixels"):
        parse_size(text)


@pytest.mark.parametrize("text", ["160", "axb", "160x90x3", ""])
def test_size_must_be_w_by_h(text):
    with pytest.raises(UsageError, match="expected WIDTHxHEIGHT"):
        parse_size(text)


def test_overlays_by_name_or_number_and_unknown_lists_the_valid_names():
    assert parse_overlay("steepness") == 101 and parse_overlay("2") == 2 and parse_overlay("Vertex-ID") == 4
    with pytest.raises(UsageError) as err:
        parse_overlay("slope")
    assert all(name in str(err.value) for name in OVERLAYS) and "'all'" in str(err.value)
    with pytest.raises(UsageError):
        parse_overlay("6")


@pytest.mark.parametrize("argv, message", [
    (["--preset", "matterhorn"], "valid presets: grossglockner"),
    (["--overlay", "slope"], "valid overlays: none (0)"),
    (["--size", "0x0"], "1..8192 pixels"),
    (["--size", "100000x100"], "1..8192 pixels"),
    (["--quality", "0"], "quality must be a number"),
    (["--preset", "karwendel"], "lies outside the data"),
])
def test_cli_bad_input_exits_2_with_clear_text(argv, message, capsys, tmp_path, jacksboro):
    assert render_main([*argv, "--out", str(tmp_path / "x.png")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_settings_reject_what_the_shaders_cannot_do():
    with pytest.raises(UsageError, match="overlay mode 6"):
        RenderSettings(overlay=6)
    with pytest.raises(UsageError, match="SSAO kernel"):
        RenderSettings(ssao_kernel=12)


def test_attribution_follows_the_data():
    class Named:
        def __init__(self, name):
            self.name = name
    assert attribution_lines(Named("DEM jacksboro_fault_dem.npz")) == [EMBEDDED_ELEVATION]
    lines = attribution_lines(Named("DEM austria_dem_wgs84.tif"), {"ortho"})
    assert lines == ["Elevation: Austrian open government data (CC BY 4.0)",
                     "Orthophotos: basemap.at (CC BY 4.0)"]
    image = np.zeros((90, 160, 3), np.uint8)
    marked = annotate(image, ["x"])
    assert marked[-5:, -5:].any() and not marked[:40].any(), "bottom-right corner only"


def _run(args, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(PROJECT))
    return subprocess.run([sys.executable, "-m", "shaderkit.cli", "render", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.usefixtures("gl_context", "jacksboro")
def test_render_command_writes_the_png_with_attribution(tmp_path):
    proc = _run(["--size", "160x90", "--mkdir", "--out", "out/terrain.png"], tmp_path)  # out/ is new
    assert proc.returncode == 0, proc.stderr
    image = np.asarray(Image.open(tmp_path / "out" / "terrain.png"))
    assert image.shape == (90, 160, 3)
    assert "wrote out/terrain.png" in proc.stderr and "tiles" in proc.stderr and "ms" in proc.stderr
    assert proc.stdout == ""
    corner = image[-12:, -60:].astype(int)
    assert (corner.max(axis=-1) > 200).any(), "white attribution text in the corner"


@pytest.mark.usefixtures("gl_context", "jacksboro")
def test_render_overlay_all_writes_one_contact_sheet(tmp_path):
    proc = _run(["--size", "96x54", "--overlay", "all", "--shadow-map-size", "256",
                 "--date", "2023-11-20T09:00", "--out", "sheet.png"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    sheet = np.asarray(Image.open(tmp_path / "sheet.png"))
    assert sheet.shape == (2 * 54, 5 * 96, 3)
    assert proc.stderr.count("render: overlay ") == len(OVERLAYS)
    assert "sun at 2023-11-20T09:00:00-05:00" in proc.stderr, "local time of the preset's region"


@pytest.mark.parametrize("argv, expected", [
    ([], {"ssao": False, "csm": False, "raymarch_shadows": False}),
    (["--ssao", "--shadows"], {"ssao": True, "csm": True, "csm_bias_fix": False, "ssao_sample_guard": False}),
    (["--ssao", "fixed", "--shadows", "fixed"], {"ssao": True, "ssao_sample_guard": True, "ssao_blur_sky": True,
                                                "csm": True, "csm_far_fix": True, "csm_bias_fix": True}),
    (["--ssao", "horizon", "--shadows", "raymarch"], {"ssao_method": "horizon", "ssao_half_res": True,
                                                      "csm": False, "raymarch_shadows": True}),
])
def test_effect_setups_by_name(argv, expected):
    import argparse

    from shaderkit.cli.render import add_arguments, settings_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    settings = settings_from_args(parser.parse_args(argv))
    assert {k: getattr(settings, k) for k in expected} == expected


@pytest.mark.usefixtures("gl_context", "jacksboro")
def test_render_with_the_fixed_effects(tmp_path):
    proc = _run(["--size", "96x54", "--ssao", "horizon", "--shadows", "fixed", "--shadow-map-size", "256",
                 "--out", "fx.png"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert np.asarray(Image.open(tmp_path / "fx.png")).shape == (54, 96, 3)


def test_unknown_effect_setup_lists_the_valid_ones(capsys):
    with pytest.raises(SystemExit) as exc:
        render_main(["--shadows", "soft"])
    assert exc.value.code == 2 and "raymarch" in capsys.readouterr().err
