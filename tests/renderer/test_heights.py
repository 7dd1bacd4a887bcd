"""Height tile encoding on synthetic values and on the real tiles of ../shared/data/alpine_tiles."""

from __future__ import annotations

import numpy as np
import pytest

from shaderkit.errors import UsageError
from shaderkit.renderer.errors import TileFormatError
from shaderkit.renderer.terrain.heights import (
    MAX_HEIGHT,
    decode_heights,
    encode_heights,
    read_height_png,
    rgb_to_raw,
    write_height_png,
)


def test_encoding_closed_form():
    h = np.array([[0.0, 763.0, 1342.75], [8191.875, 0.0625, 3798.3]])
    rgb = encode_heights(h)
    raw = np.rint(h * 8).astype(int)
    np.testing.assert_array_equal(rgb[..., 0], raw >> 8)
    np.testing.assert_array_equal(rgb[..., 1], raw & 255)
    assert not rgb[..., 2].any()
    assert rgb_to_raw(rgb)[0, 1] == 6104  # 763.0 m
    # decoding is exact on the 1/8 m grid and within 1/16 m of the input elsewhere
    assert np.max(np.abs(decode_heights(rgb) - h)) <= 1 / 16 + 1e-12


def test_encoding_clamps_and_refuses_nan():
    rgb = encode_heights(np.array([[-20.0, 9000.0]]))
    np.testing.assert_array_equal(decode_heights(rgb), [[0.0, MAX_HEIGHT]])
    with pytest.raises(UsageError, match="finite"):
        encode_heights(np.array([[np.nan]]))


def test_png_round_trip_is_lossless():
    rng = np.random.default_rng(3)
    h = rng.uniform(0, 8191, (65, 65))
    rgb = encode_heights(h)
    back = read_height_png(write_height_png(rgb))
    np.testing.assert_array_equal(back, rgb)


def test_bad_png_is_a_clear_error():
    with pytest.raises(TileFormatError, match="not a readable PNG"):
        read_height_png(b"not a png", "x.png")
    with pytest.raises(TileFormatError, match="65 x 65"):
        read_height_png(_png_of_size(10), "small.png")


def _png_of_size(n):
    import io

    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(np.zeros((n, n, 3), np.uint8)).save(out, format="PNG")
    return out.getvalue()


@pytest.mark.parametrize("name, size, first, second, lo, hi", [
    ("test-tile-64.png", 64, 6104, 5665, 3535, 10742),
    ("test-tile-65.png", 65, 3744, 3718, 3350, 9178),
])
def test_real_tiles(alpine_tiles, name, size, first, second, lo, hi):
    rgb = read_height_png((alpine_tiles / name).read_bytes(), name)
    assert rgb.shape == (size, size, 3)
    raw = rgb_to_raw(rgb)
    # README: pixel [0, 0] and [0, 1] (row 0, columns 0 and 1), and the raw range
    assert (raw[0, 0], raw[0, 1]) == (first, second)
    assert (raw.min(), raw.max()) == (lo, hi)
    h = decode_heights(rgb)
    assert h[0, 0] == pytest.approx(first / 8)
    assert (h.min(), h.max()) == (lo / 8, hi / 8)
    # the format's blue channel is unused, and re-encoding reproduces the tile exactly
    assert not rgb[..., 2].any()
    np.testing.assert_array_equal(encode_heights(h), rgb)
