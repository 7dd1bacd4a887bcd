"""URL scene state: the original's default string, strict decoding, round trips."""

from __future__ import annotations

import base64
import json
import math
import struct
import zlib
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shaderkit.cli.scene import url_main
from shaderkit.errors import UsageError
from shaderkit.renderer.scene import urlstate
from shaderkit.renderer.scene.ubo_blocks import SHARED_CONFIG
from shaderkit.renderer.scene.urlstate import (
    GeoPoint,
    UrlState,
    UrlStateError,
    decode_config,
    decode_query,
    default_config,
    encode_config,
    encode_query,
    pack_payload,
    unpack_payload,
)

ORIGINAL_DEFAULT = ("AAABEHjas__AAAb26PQFKP2ocrkDkN6PRsOAPS79D_DTcP0_ILQDB6q4gwOqeXDxpAOo-nGYiwUwovEVoGIo4gDYC"
                    "hwa")
FIELD_NAMES = [f.name for f in SHARED_CONFIG.fields]


def _frame(payload: bytes, declared: int | None = None, level: int = 9) -> str:
    head = (len(payload) if declared is None else declared).to_bytes(4, "big")
    return base64.urlsafe_b64encode(head + zlib.compress(payload, level)).rstrip(b"=").decode()


def _raw_payload(text: str) -> bytes:
    raw = base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))
    return zlib.decompress(raw[4:])


# --- the layout and the original's string ----------------------------------------------------

def test_layout_is_28_doubles_and_12_uints():
    assert urlstate.PAYLOAD_SIZE == 272 == 28 * 8 + 12 * 4
    assert urlstate.PAYLOAD_FORMAT == ">" + "d" * 28 + "I" * 12
    floats = sum(4 if f.type == "vec4" else 1 for f in SHARED_CONFIG.fields if f.glsl_type.base == "float")
    assert floats == 28 and {"pad0", "pad1"} <= set(FIELD_NAMES)  # the padding floats travel too


def test_original_default_string_decodes_to_the_defaults():
    raw = base64.urlsafe_b64decode(ORIGINAL_DEFAULT + "=" * (-len(ORIGINAL_DEFAULT) % 4))
    assert raw[:4] == (272).to_bytes(4, "big") and raw[4:6] == b"\x78\xda"  # zlib level 9
    payload = zlib.decompress(raw[4:])
    doubles = struct.unpack(">28d", payload[:224])
    assert doubles[4:8] == (float(np.float32(3 ** -0.5)), -float(np.float32(3 ** -0.5)),
                            -float(np.float32(3 ** -0.5)), 0.0)  # float32 widened; w = 0 included
    assert doubles[26:28] == (0.0, 0.0)  # pad0, pad1
    config = decode_config(ORIGINAL_DEFAULT)
    assert config == default_config() and list(config) == FIELD_NAMES
    stored = SHARED_CONFIG.unpack(SHARED_CONFIG.pack(config))
    for name, value in SHARED_CONFIG.defaults().items():
        assert np.array_equal(stored[name], value), name
    assert config["ssao_kernel"] == 32 and config["normal_mode"] == 1
    assert config["material_light_response"] == (1.5, 3.0, 0.0, 32.0)


def test_encoding_the_defaults_gives_the_same_payload():
    ours = encode_config(default_config())
    assert _raw_payload(ours) == _raw_payload(ORIGINAL_DEFAULT) == pack_payload(default_config())
    assert decode_config(ours) == decode_config(ORIGINAL_DEFAULT)


# --- malformed config ------------------------------------------------------------------------

def _payload_with(**doubles) -> bytes:
    flat = list(struct.unpack(urlstate.PAYLOAD_FORMAT, pack_payload(default_config())))
    for index, value in doubles.items():
        flat[int(index[1:])] = value
    return struct.pack(urlstate.PAYLOAD_FORMAT, *flat)


@pytest.mark.parametrize("text, match", [
    ("AAAB!Hja", "alphabet"),
    ("AAABEHja+s", "alphabet"),        # standard base64, not URL-safe
    ("AAABE", "base64"),               # 5 characters cannot be base64
    ("AAAB===", "padding"),
    ("AAAB", "too short"),
    (ORIGINAL_DEFAULT[:40], "truncated|bad zlib"),
    (_frame(b"\0" * 264), "declares 264"),                   # one uint short
    (_frame(b"\0" * 280), "declares 280"),                   # two uints too many
    (_frame(b"\0" * 264, declared=272), "inflates to 264"),  # the header lies
    (_frame(b"\0" * 300, declared=272), "inflates past"),
    (_frame(b"\0" * 200_000, declared=272), "inflates past"),  # a small zlib bomb
    (_frame(b"\xff" * 4, declared=0xFFFFFFFF), "declares 4294967295"),
    (_frame(_payload_with(d0=math.nan)), "sun_light = nan"),
    (_frame(_payload_with(d24=math.inf)), "overlay_strength = inf"),
    (_frame(_payload_with(d27=1e300)), "pad1 = 1e\\+300"),
    ("A" * 2000, "limit"),
])
def test_malformed_config_is_a_clear_error(text, match):
    with pytest.raises(UrlStateError, match=match) as info:
        decode_config(text)
    assert isinstance(info.value, UsageError) and info.value.key == "config"


def test_stray_bytes_after_the_stream_are_an_error():
    raw = (272).to_bytes(4, "big") + zlib.compress(pack_payload(default_config())) + b"junk"
    with pytest.raises(UrlStateError, match="stray"):
        decode_config(base64.urlsafe_b64encode(raw).decode().rstrip("="))


def test_bomb_never_inflates_more_than_needed(monkeypatch):
    sizes = []
    real = zlib.decompressobj

    class Spy:
        def __init__(self):
            self._d = real()

        def decompress(self, data, max_length=0):
            out = self._d.decompress(data, max_length)
            sizes.append((max_length, len(out)))
            return out

        def __getattr__(self, name):
            return getattr(self._d, name)

    monkeypatch.setattr(urlstate.zlib, "decompressobj", Spy)
    with pytest.raises(UrlStateError):
        decode_config(_frame(b"\0" * 200_000, declared=272))
    assert sizes == [(273, 273)]


def test_padded_base64_is_accepted():
    assert decode_config(ORIGINAL_DEFAULT + "=" * (-len(ORIGINAL_DEFAULT) % 4)) == default_config()


def test_uncompressible_config_fits_the_limit():
    rng = np.random.default_rng(0)
    values = default_config()
    for name in FIELD_NAMES:
        v = values[name]
        if isinstance(v, tuple):
            values[name] = tuple(float(np.float32(x)) for x in rng.normal(size=4))
        elif isinstance(v, int):
            values[name] = int(rng.integers(0, 2**32))
    text = encode_config(values, level=0)
    assert len(text) < urlstate.MAX_CONFIG_CHARS and decode_config(text) == values


# --- encoding a config -----------------------------------------------------------------------

def test_encode_requires_every_field_and_no_unknown_one():
    values = default_config()
    del values["csm_enabled"]
    with pytest.raises(UrlStateError, match="21 of 22 fields given; missing csm_enabled"):
        encode_config(values)
    with pytest.raises(UrlStateError, match="ssao_enabled"):
        encode_config({**default_config(), "ssao_enable": 1})
    for bad in ({"sun_light": (1, 1, 1)}, {"ssao_kernel": -1}, {"ssao_kernel": 2**32},
                {"overlay_strength": math.nan}, {"phong_enabled": 0.5}):
        with pytest.raises(UrlStateError):
            encode_config({**default_config(), **bad})


def test_floats_are_stored_as_float32_like_the_uniform_buffer():
    values = {**default_config(), "overlay_strength": 0.1}
    assert decode_config(encode_config(values))["overlay_strength"] == float(np.float32(0.1))
    assert unpack_payload(_payload_with(d24=0.1))["overlay_strength"] == float(np.float32(0.1))


# --- the other keys --------------------------------------------------------------------------

FULL = ("https://alpinemaps.org/?config=" + ORIGINAL_DEFAULT
        + "&campos=47.073867_12.694470_3798.00&lookat=47.079000_12.700000_3500.50"
          "&date=2022-11-14T11%3A45%3A02&quality=2.5#frag")


def test_full_query():
    state = decode_query(FULL)
    assert state.config == default_config()
    assert state.campos == GeoPoint(47.073867, 12.69447, 3798.0)
    assert state.lookat == GeoPoint(47.079, 12.7, 3500.5)
    assert state.date == datetime(2022, 11, 14, 11, 45, 2) and state.date.tzinfo is None
    assert state.quality == 2.5
    text = encode_query(state)
    assert "date=2022-11-14T11%3A45%3A02" in text and "campos=47.073867_12.694470_3798.00" in text
    assert decode_query(text) == state
    assert decode_query("?" + text) == state == decode_query(text + "&")


def test_view_page_keys_belong_in_the_fragment():
    # /view writes its own settings after '#': the query stays the original's format
    url = ("http://127.0.0.1:8000/view?campos=47.068000_12.690000_4200.00&quality=0.5"
           "#client=chromium&maxzoom=12")
    assert decode_query(url) == UrlState(campos=GeoPoint(47.068, 12.69, 4200.0), quality=0.5)
    for key in ("client", "maxzoom", "pipeline", "ssao", "shadows", "shadowmap"):
        with pytest.raises(UrlStateError, match=rf"unknown key '{key}'.*/view page setting.*after '#'"):
            decode_query(f"quality=1&{key}=x")
    with pytest.raises(UrlStateError) as info:
        decode_query("zoom=3")
    assert "/view" not in str(info.value)     # no hint for a key that is nobody's


def test_absent_keys_are_none_not_defaults():
    assert decode_query("") == UrlState()
    assert decode_query("quality=1") == UrlState(quality=1.0)
    assert encode_query(UrlState()) == ""


def test_dates_with_offsets_and_milliseconds():
    state = decode_query("date=2022-11-14T11%3A45%3A02.250%2B01%3A00")
    assert state.date == datetime(2022, 11, 14, 11, 45, 2, 250000, tzinfo=timezone(timedelta(hours=1)))
    assert decode_query(encode_query(state)) == state
    with pytest.raises(UrlStateError, match="milliseconds"):
        encode_query(UrlState(date=datetime(2022, 1, 1, 0, 0, 0, 1)))


@pytest.mark.parametrize("query, key", [
    ("campos=47_12", "campos"), ("campos=47.1_12.2_nan", "campos"), ("lookat=95_0_0", "lookat"),
    ("campos=1_0_1e999", "campos"), ("campos=1_0_0x10", "campos"), ("campos=1_000_1_0", "campos"),
    ("date=2022-11-14", "date"), ("date=2022-13-14T11%3A45%3A02", "date"),
    ("date=2022-11-14T11%3A45%3A02 extra", "date"),
    ("quality=0", "quality"), ("quality=-1", "quality"), ("quality=inf", "quality"),
    ("quality=", "quality"), ("quality", "quality"), ("quality=1&quality=2", "quality"),
    ("zoom=3", "query"), ("date=%FF", "date"), ("x" * 9000, "query"),
])
def test_malformed_keys_are_clear_errors(query, key):
    with pytest.raises(UrlStateError) as info:
        decode_query(query)
    assert info.value.key == key and str(info.value).startswith(f"url state {key}: ")


# --- property tests --------------------------------------------------------------------------

def _field_strategy(f):
    if f.glsl_type.base == "uint":
        return st.integers(0, 2**32 - 1)
    scalar = st.floats(width=32, allow_nan=False, allow_infinity=False)
    return st.tuples(*[scalar] * 4) if f.type == "vec4" else scalar


configs = st.fixed_dictionaries({f.name: _field_strategy(f) for f in SHARED_CONFIG.fields})
points = st.builds(GeoPoint, st.floats(-90, 90), st.floats(-180, 180), st.floats(-500, 9000))
dates = st.datetimes(datetime(1900, 1, 1), datetime(2200, 1, 1)).map(
    lambda d: d.replace(microsecond=d.microsecond // 1000 * 1000))
states = st.builds(UrlState, config=st.none() | configs, campos=st.none() | points,
                   lookat=st.none() | points, date=st.none() | dates,
                   quality=st.none() | st.floats(1e-6, 1e6))


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(configs)
def test_config_round_trip_is_exact(values):
    assert decode_config(encode_config(values)) == values  # float32-exact values survive


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(states)
def test_query_round_trip(state):
    first = decode_query(encode_query(state))
    assert encode_query(first) == encode_query(state)          # formatting is idempotent
    assert decode_query(encode_query(first)) == first          # encode(decode(x)) decodes the same
    assert first.config == state.config and first.date == state.date
    if state.campos is not None:
        assert abs(first.campos.lat - state.campos.lat) <= 5e-7 + 1e-12
        assert abs(first.campos.alt - state.campos.alt) <= 5e-3 + 1e-9
    if state.quality is not None:
        assert first.quality == state.quality                  # shortest repr round-trips


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(st.integers(0, len(ORIGINAL_DEFAULT) - 1), st.sampled_from("AZaz09-_!=+/ ~"),
       st.integers(0, 3))
def test_mutated_strings_decode_or_fail_cleanly(pos, char, cut):
    text = (ORIGINAL_DEFAULT[:pos] + char + ORIGINAL_DEFAULT[pos + 1:])[:len(ORIGINAL_DEFAULT) - cut]
    try:
        config = decode_config(text)
    except UrlStateError:
        return
    assert list(config) == FIELD_NAMES  # a mutation zlib's checksum cannot see still decodes fully


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.text(max_size=200) | st.builds("{}={}".format, st.sampled_from(urlstate.KEYS),
                                         st.text(alphabet=st.characters(codec="ascii"), max_size=80)))
def test_arbitrary_queries_never_crash(text):
    try:
        decode_query(text)
    except UrlStateError:
        pass


# --- command line ----------------------------------------------------------------------------

def test_cli_decode_encode_round_trip(tmp_path, capsys):
    assert url_main(["decode", FULL, "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["config"]["sun_light_dir"][3] == 0.0 and obj["date"] == "2022-11-14T11:45:02"
    path = tmp_path / "state.json"
    path.write_text(json.dumps(obj))
    assert url_main(["encode", "--from-json", str(path)]) == 0
    assert decode_query(capsys.readouterr().out.strip()) == decode_query(FULL)
    assert url_main(["encode"]) == 0
    assert decode_config(capsys.readouterr().out.strip().removeprefix("config=")) == default_config()
    assert url_main(["decode", "campos=1_2_3"]) == 0
    assert "campos:" in capsys.readouterr().out


def test_cli_errors_exit_2(tmp_path, capsys):
    assert url_main(["decode", "config=AAAB!"]) == 2
    assert "alphabet" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    for text in ("{", json.dumps({"config": {"sun_light": [1, 1, 1, 1]}}), json.dumps({"zoom": 1}),
                 json.dumps({"campos": [1, 2, 3]})):
        bad.write_text(text)
        assert url_main(["encode", "--from-json", str(bad)]) == 2
    assert url_main(["encode", "--from-json", str(tmp_path / "missing.json")]) == 2
