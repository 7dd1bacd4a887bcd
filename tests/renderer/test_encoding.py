"""Octahedral normals (original and correct), the id hash colour and the steepness bins."""

from __future__ import annotations

import numpy as np
import pytest

from shaderkit.renderer.reference.encoding import (
    STEEPNESS_COLOURS,
    angle_deg,
    fibonacci_sphere,
    hash_colour,
    id_hash,
    octahedral_decode,
    octahedral_decode_original,
    octahedral_encode,
    octahedral_encode_original,
    octahedral_encode_precise,
    steepness_bin,
    steepness_overlay,
)

S = 1 / np.sqrt(2)
EPS = 1e-6


def hard_vectors() -> np.ndarray:
    """The hard cases of REFERENCE section 5, normalised."""
    v = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1),
         (1, 0, -0.0), (0.6, -0.8, -0.0), (-S, S, -0.0),  # z = -0.0
         (S, S, 0), (S, -S, 0), (-S, S, 0), (-S, -S, 0)]
    v += [(sx, sy, sz) for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)]  # octant centres
    for sx in (1, -1):
        for sy in (1, -1):
            for z in (EPS, -EPS):  # |x| + |y| = 1 -+ eps in octahedral space
                r = (1 - abs(z)) / 2
                v.append((sx * r, sy * r, z))
                v.append((sx * (1 - abs(z)), 0.0, z))
    v = np.array(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_hard_vectors_round_trip():
    v = hard_vectors()
    for dtype in (np.float64, np.float32):
        back = octahedral_decode(octahedral_encode(v, dtype=dtype), dtype=dtype)
        # the reference's "max 0.0037 deg" is rounded: a lower octant centre reaches 0.003709
        # (float32 arithmetic, as on a GPU, adds ~1e-5 deg)
        assert angle_deg(v, back).max() <= (0.00371 if dtype is np.float64 else 0.00373), dtype
    assert angle_deg(v, octahedral_decode(octahedral_encode_precise(v))).max() <= 0.0025
    # exact codes for the axes
    codes = octahedral_encode(np.array([[0, 0, 1.0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, -1]]))
    assert codes.tolist() == [[32768, 32768], [65535, 32768], [0, 32768], [32768, 65535], [32768, 0],
                              [65535, 65535]]
    # z = -0.0 is the upper hemisphere's equator: same code as z = +0.0, in both encoders
    for x, y in ((1, 0), (0.6, -0.8), (-S, S)):
        np.testing.assert_array_equal(octahedral_encode([x, y, -0.0]), octahedral_encode([x, y, 0.0]))
        np.testing.assert_array_equal(octahedral_encode_original([x, y, -0.0]),
                                      octahedral_encode_original([x, y, 0.0]))


def test_tiny_non_normalised_and_degenerate_input():
    v = np.array([[3.0, -4.0, 12.0], [1e-30, 2e-30, -3e-30], [1e-40, 0, 1e-40]])
    unit = v / np.linalg.norm(v, axis=1, keepdims=True)
    assert angle_deg(unit, octahedral_decode(octahedral_encode(v))).max() <= 0.0037
    # zero, NaN and infinite vectors encode +z, never garbage
    for bad in ([0, 0, 0], [np.nan, 0, 1], [np.inf, 0, 0]):
        np.testing.assert_array_equal(octahedral_encode(np.array(bad, dtype=float)), [32768, 32768])
    assert octahedral_encode(np.zeros((2, 5, 3))).shape == (2, 5, 2)


@pytest.mark.slow
def test_full_sphere_error_of_the_correct_encoder():
    v = fibonacci_sphere(1_000_000)
    err = angle_deg(v, octahedral_decode(octahedral_encode(v)))
    assert err.max() <= 0.0037
    assert err.mean() == pytest.approx(0.0013, abs=0.0002)
    precise = angle_deg(v[:200_000], octahedral_decode(octahedral_encode_precise(v[:200_000])))
    assert precise.max() <= 0.0025 and precise.max() < err.max()


def test_the_original_fails_on_the_lower_hemisphere():
    v = fibonacci_sphere(400_000)
    err = angle_deg(v, octahedral_decode_original(octahedral_encode_original(v)))
    up = v[:, 2] >= 0
    # upward normals (all terrain has) are fine, truncation costs twice the error
    assert 0.0037 < err[up].max() <= 0.0074
    # about half of the downward ones decode mirrored, by up to 180 degrees
    wrong = err[~up] > 0.01  # beyond any quantisation error
    assert wrong.mean() == pytest.approx(0.5, abs=0.02)
    assert err[~up].max() > 179.0
    x, y = v[~up, 0], v[~up, 1]
    mixed = (x < 0) != (y < 0)  # exactly the quadrants where the one shared sign is wrong
    assert np.all(wrong[mixed & (np.abs(x) > 1e-3) & (np.abs(y) > 1e-3)])
    assert not wrong[~mixed].any()


def test_original_truncates():
    # a value that rounds up but truncates down
    n = np.array([0.3, 0.2, 0.5])
    e = (n[:2] / np.abs(n).sum()) * 0.5 + 0.5
    np.testing.assert_array_equal(octahedral_encode_original(n), np.floor(e * 65535))
    np.testing.assert_array_equal(octahedral_encode(n), np.floor(e * 65535 + 0.5))


def python_hash(a: int) -> int:
    """An independent oracle: plain Python integers, masked to 32 bits after every step."""
    m = 0xFFFFFFFF
    b = ((a + 2127912214) + (a << 12)) & m
    b = ((b ^ 3345072700) ^ (b >> 19)) & m
    b = ((b + 374761393) + (b << 5)) & m
    b = ((b + 3551683692) ^ (b << 9)) & m
    b = ((b + 4251993797) + (b << 3)) & m
    b = ((b ^ 3042660105) ^ (b >> 16)) & m
    return b


def test_id_hash_wraps_like_uint32():
    values = [0, 1, 2, 17, 18, 1000, 8959, 2 ** 31, 2 ** 32 - 1]
    assert id_hash(np.array(values, dtype=np.int64)).tolist() == [python_hash(v) for v in values]
    assert int(id_hash(5)) == python_hash(5)
    assert int(id_hash(-1)) == python_hash(2 ** 32 - 1)  # an int wraps as GLSL's uint() does
    c = hash_colour(np.array([3, 4]))
    b = python_hash(3)
    np.testing.assert_allclose(c[0], [(b & 255) / 255, ((b >> 8) & 255) / 255, ((b >> 16) & 255) / 255])
    assert c.shape == (2, 3) and not np.allclose(c[0], c[1])
    with pytest.raises(TypeError):
        id_hash(1.5)


def test_steepness_bins():
    # steep = 1 - n.z; bin = int(steep * 8 + 0.5)
    nz = np.array([1.0, 0.94, 0.9374, 0.5, 0.0625, 0.0, -0.0624, -0.0625, -1.0])
    assert steepness_bin(nz, clamp=False).tolist() == [0, 0, 1, 4, 8, 8, 8, 9, 16]
    assert steepness_bin(nz).tolist() == [0, 0, 1, 4, 8, 8, 8, 8, 8]
    rgba = steepness_overlay(np.array([[0, 0, 1.0], [0.6, 0, 0.8], [1, 0, 0]]), np.array([0.0, 10000.0, -1.0]))
    np.testing.assert_allclose(rgba[0, :3], np.array([254, 249, 249]) / 255)
    np.testing.assert_allclose(rgba[1, :3], STEEPNESS_COLOURS[2] / 255)  # 1 - 0.8 = 0.2 -> bin 2
    assert rgba[:, 3].tolist() == [1.0, 0.5, 0.0]  # fades to 0 at 20 km; sky (d < 0) is 0
    assert len(STEEPNESS_COLOURS) == 9
