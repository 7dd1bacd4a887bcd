"""Scene state in the URL, compatible with the original's web build.

    ?config=B64URL&campos=LAT_LON_ALT&lookat=LAT_LON_ALT&date=2022-11-14T11%3A45%3A02&quality=2
        decode_query(text) -> UrlState(config, campos, lookat, date, quality) -> encode_query(state)

config = base64url without '=' of qCompress(payload): a 4-byte big-endian length, then a zlib
stream.  The payload is shared_config in declaration order, big-endian, every float component
an 8-byte double and every uint 4 bytes (QDataStream at double precision): 6 vec4 (24 doubles,
sun_light_dir's w included) + overlay_strength, ssao_falloff_to_value and the two padding
floats (4 doubles) + 12 uints = 28 * 8 + 12 * 4 = 272 bytes.  The original stores floats, so
every decoded double is rounded to float32, as the uniform buffer holds it.
campos / lookat are true metres (not world z).  date is wall-clock local time without a zone:
it decodes to a naive datetime and ``scene.sun`` needs the zone given explicitly.
A missing key decodes to None; every malformed value is a ``UrlStateError``.
"""

from __future__ import annotations

import base64
import binascii
import math
import re
import struct
import zlib
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Mapping, NamedTuple
from urllib.parse import quote, unquote

import numpy as np

from shaderkit.errors import UsageError
from shaderkit.renderer.scene.ubo_blocks import SHARED_CONFIG

KEYS = ("config", "campos", "lookat", "date", "quality")
# the /view page's own settings (server/static/view/pageurl.js, effects.js): not scene state; the
# page keeps them in the fragment (/view?campos=...#client=me&maxzoom=12), which decode_query never reads
VIEW_PAGE_KEYS = ("client", "maxzoom", "pipeline", "ssao", "shadows", "shadowmap")
_CODES = {"float": "d", "uint": "I", "int": "i", "bool": "I"}
PAYLOAD_FORMAT = ">" + "".join(_CODES[f.glsl_type.base] * math.prod(f.value_shape or (1,))
                               for f in SHARED_CONFIG.fields)
PAYLOAD_SIZE = struct.calcsize(PAYLOAD_FORMAT)  # 272
MAX_CONFIG_CHARS = 1024   # a real one is ~90; even incompressible 272 bytes stay under 400
MAX_QUERY_CHARS = 8192
_B64URL = re.compile(r"[A-Za-z0-9_-]*={0,2}\Z")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")  # no nan/inf/hex/1_0
_DATE = re.compile(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(?:\.\d{1,6})?(?:Z|[+-]\d{2}:\d{2})?\Z")
_F32_MAX = float(np.finfo(np.float32).max)


class UrlStateError(UsageError):
    """A URL state value that cannot be read or written; ``key`` names the URL key."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key, self.message = key, message

    def __str__(self) -> str:
        return f"url state {self.key}: {self.message}"


class GeoPoint(NamedTuple):
    lat: float   # degrees
    lon: float   # degrees
    alt: float   # true metres above sea level


@dataclass(frozen=True)
class UrlState:
    config: dict[str, Any] | None = None
    campos: GeoPoint | None = None
    lookat: GeoPoint | None = None
    date: datetime | None = None
    quality: float | None = None

    def to_json(self) -> dict:
        return {"config": None if self.config is None else
                {k: list(v) if isinstance(v, tuple) else v for k, v in self.config.items()},
                "campos": self.campos and self.campos._asdict(),
                "lookat": self.lookat and self.lookat._asdict(),
                "date": None if self.date is None else _format_date(self.date),
                "quality": self.quality}

    @classmethod
    def from_json(cls, obj: Any) -> "UrlState":
        if not isinstance(obj, Mapping) or set(obj) - set(KEYS):
            extra = sorted(set(obj) - set(KEYS)) if isinstance(obj, Mapping) else type(obj).__name__
            raise UrlStateError("json", f"want an object with keys from {', '.join(KEYS)}; got {extra}")
        get = lambda k, f: None if obj.get(k) is None else f(obj[k])  # noqa: E731
        return cls(config=get("config", lambda v: canonical_config(v)),
                   campos=get("campos", lambda v: _point_from_json("campos", v)),
                   lookat=get("lookat", lambda v: _point_from_json("lookat", v)),
                   date=get("date", lambda v: decode_date(_need_str("date", v))),
                   quality=get("quality", lambda v: _check_quality(v)))


# --- config -----------------------------------------------------------------------------

def default_config() -> dict[str, Any]:
    """shared_config's defaults in this module's notation (tuples for vectors, float32-exact)."""
    return canonical_config(SHARED_CONFIG.defaults())


def canonical_config(values: Mapping[str, Any]) -> dict[str, Any]:
    """Every field present and valid, floats rounded to float32; an error names what is wrong."""
    if not isinstance(values, Mapping):
        raise UrlStateError("config", f"want a mapping of shared_config fields, got {values!r}")
    names = [f.name for f in SHARED_CONFIG.fields]
    missing = [n for n in names if n not in values]
    if missing:
        raise UrlStateError("config", f"{len(values)} of {len(names)} fields given; missing "
                                      f"{', '.join(missing)}")
    try:
        stored = SHARED_CONFIG.unpack(SHARED_CONFIG.pack(values))  # unknown names, NaN, ranges
    except UsageError as err:
        raise UrlStateError("config", str(err)) from None
    return {n: tuple(v.tolist()) if isinstance(v, np.ndarray) else
            (float(v) if isinstance(v, float) else int(v)) for n, v in stored.items()}


def pack_payload(values: Mapping[str, Any]) -> bytes:
    """The 272 big-endian bytes the original hands to qCompress."""
    flat = []
    for v in canonical_config(values).values():
        flat.extend(v if isinstance(v, tuple) else (v,))
    return struct.pack(PAYLOAD_FORMAT, *flat)


def unpack_payload(payload: bytes) -> dict[str, Any]:
    if len(payload) != PAYLOAD_SIZE:
        raise UrlStateError("config", f"payload has {len(payload)} bytes; shared_config needs "
                                      f"{PAYLOAD_SIZE} ({_layout_text()})")
    flat, out, pos = struct.unpack(PAYLOAD_FORMAT, payload), {}, 0
    for f in SHARED_CONFIG.fields:
        n = math.prod(f.value_shape or (1,))
        vals = flat[pos:pos + n]
        pos += n
        if f.glsl_type.base == "float":
            bad = [v for v in vals if not math.isfinite(v) or abs(v) > _F32_MAX]
            if bad:
                raise UrlStateError("config", f"{f.name} = {bad[0]!r} is not a finite float32")
            vals = tuple(float(np.float32(v)) for v in vals)
        out[f.name] = vals if f.value_shape else vals[0]
    return canonical_config(out)


def _layout_text() -> str:
    return f"{PAYLOAD_FORMAT.count('d')} doubles + {PAYLOAD_FORMAT.count('I')} uints"


def encode_config(values: Mapping[str, Any], level: int = 9) -> str:
    """qCompress framing + base64url; level 9 is what the original's string was made with."""
    payload = pack_payload(values)
    framed = len(payload).to_bytes(4, "big") + zlib.compress(payload, level)
    return base64.urlsafe_b64encode(framed).rstrip(b"=").decode("ascii")


def decode_config(text: str) -> dict[str, Any]:
    if len(text) > MAX_CONFIG_CHARS:
        raise UrlStateError("config", f"{len(text)} characters is more than a shared_config "
                                      f"needs (limit {MAX_CONFIG_CHARS})")
    if not _B64URL.match(text):
        bad = next((c for c in text.rstrip("=") if not re.match(r"[A-Za-z0-9_-]", c)), None)
        raise UrlStateError("config", "more than two '=' of padding" if bad is None
                            else f"{bad!r} is not in the URL-safe base64 alphabet")
    body = text.rstrip("=")
    try:
        raw = base64.urlsafe_b64decode(body + "=" * (-len(body) % 4))
    except binascii.Error as err:
        raise UrlStateError("config", f"bad base64 ({err})") from None
    if len(raw) < 6:
        raise UrlStateError("config", f"{len(raw)} bytes is too short for qCompress data")
    declared = int.from_bytes(raw[:4], "big")
    if declared != PAYLOAD_SIZE:
        raise UrlStateError("config", f"qCompress header declares {declared} bytes; shared_config "
                                      f"is {PAYLOAD_SIZE} ({_layout_text()})")
    return unpack_payload(_inflate(raw[4:], PAYLOAD_SIZE))


def _inflate(data: bytes, size: int) -> bytes:
    """At most ``size`` + 1 bytes are ever produced: a zlib bomb stops there."""
    stream = zlib.decompressobj()
    try:
        out = stream.decompress(data, size + 1)
    except zlib.error as err:
        raise UrlStateError("config", f"bad zlib stream ({err})") from None
    if len(out) > size or stream.unconsumed_tail:
        raise UrlStateError("config", f"zlib stream inflates past the declared {size} bytes")
    if not stream.eof:
        raise UrlStateError("config", f"zlib stream is truncated ({len(out)} of {size} bytes)")
    if stream.unused_data:
        raise UrlStateError("config", f"{len(stream.unused_data)} stray bytes after the zlib stream")
    if len(out) != size:
        raise UrlStateError("config", f"zlib stream inflates to {len(out)} bytes, header says {size}")
    return out


# --- campos / lookat, date, quality ---------------------------------------------------------

def _number(key: str, text: str) -> float:
    if not _NUMBER.match(text):
        raise UrlStateError(key, f"{text!r} is not a decimal number")
    value = float(text)
    if not math.isfinite(value):
        raise UrlStateError(key, f"{text!r} is out of range")
    return value


def _check_point(key: str, lat: float, lon: float, alt: float) -> GeoPoint:
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
               for v in (lat, lon, alt)):
        raise UrlStateError(key, f"lat, lon, alt must be finite numbers, got {(lat, lon, alt)}")
    if abs(lat) > 90 or abs(lon) > 180:
        raise UrlStateError(key, f"lat {lat} / lon {lon} outside [-90, 90] / [-180, 180]")
    return GeoPoint(float(lat), float(lon), float(alt))


def decode_point(key: str, text: str) -> GeoPoint:
    parts = text.split("_")
    if len(parts) != 3:
        raise UrlStateError(key, f"want lat_lon_alt, got {text!r}")
    return _check_point(key, *(_number(key, p) for p in parts))


def encode_point(key: str, point) -> str:
    p = _check_point(key, *point)
    return f"{p.lat:.6f}_{p.lon:.6f}_{p.alt:.2f}"


def _point_from_json(key: str, obj: Any) -> GeoPoint:
    if not isinstance(obj, Mapping) or set(obj) != {"lat", "lon", "alt"}:
        raise UrlStateError(key, f"want {{'lat', 'lon', 'alt'}}, got {obj!r}")
    return _check_point(key, obj["lat"], obj["lon"], obj["alt"])


def _need_str(key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise UrlStateError(key, f"want a string, got {value!r}")
    return value


def decode_date(text: str) -> datetime:
    """ISO local time as Qt writes it; naive unless the text carries an offset."""
    if not _DATE.match(text):
        raise UrlStateError("date", f"want YYYY-MM-DDThh:mm:ss, got {text!r}")
    try:
        return datetime.fromisoformat(text)
    except ValueError as err:
        raise UrlStateError("date", f"{text!r}: {err}") from None


def _format_date(value: datetime) -> str:
    if not isinstance(value, datetime):
        raise UrlStateError("date", f"want a datetime, got {value!r}")
    if value.microsecond % 1000:
        raise UrlStateError("date", f"{value.isoformat()}: the URL keeps milliseconds at most")
    return value.isoformat(timespec="milliseconds" if value.microsecond else "seconds")


def _check_quality(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise UrlStateError("quality", f"want a finite number > 0, got {value!r}")
    return float(value)


def _format_quality(value: float) -> str:
    text = repr(_check_quality(value))
    return text[:-2] if text.endswith(".0") else text  # QString::number(2.0) writes "2"


# --- whole query ---------------------------------------------------------------------------

def decode_query(text: str) -> UrlState:
    """A URL, '?query' or 'query' -> UrlState; unknown or repeated keys are errors; the
    fragment ('#...', where /view keeps its own settings) is not read."""
    if len(text) > MAX_QUERY_CHARS:
        raise UrlStateError("query", f"{len(text)} characters (limit {MAX_QUERY_CHARS})")
    query = text.split("?", 1)[1] if "?" in text else text
    query = query.split("#", 1)[0]
    found: dict[str, str] = {}
    for part in filter(None, query.split("&")):
        key, sep, value = part.partition("=")
        key = unquote(key)
        if key not in KEYS:
            hint = (f"; {key!r} is a /view page setting, not scene state: give it after '#' "
                    f"(/view?campos=...#{key}=...), as the page writes its own URL"
                    if key in VIEW_PAGE_KEYS else "")
            raise UrlStateError("query", f"unknown key {key!r} (known: {', '.join(KEYS)}){hint}")
        if not sep or key in found:
            raise UrlStateError(key, "given twice" if sep else "has no '=value'")
        try:
            found[key] = unquote(value, errors="strict")
        except UnicodeDecodeError:
            raise UrlStateError(key, "percent-encoding is not UTF-8") from None
    point = lambda k: decode_point(k, found[k]) if k in found else None  # noqa: E731
    return UrlState(config=decode_config(found["config"]) if "config" in found else None,
                    campos=point("campos"), lookat=point("lookat"),
                    date=decode_date(found["date"]) if "date" in found else None,
                    quality=_check_quality(_number("quality", found["quality"]))
                    if "quality" in found else None)


def encode_query(state: UrlState) -> str:
    """'key=value&...' without '?', keys in the order of ``KEYS``; None keys are left out."""
    parts = []
    if state.config is not None:
        parts.append("config=" + encode_config(state.config))
    for key in ("campos", "lookat"):
        if getattr(state, key) is not None:
            parts.append(f"{key}={encode_point(key, getattr(state, key))}")
    if state.date is not None:
        parts.append("date=" + quote(_format_date(state.date), safe="-.T"))
    if state.quality is not None:
        parts.append("quality=" + _format_quality(state.quality))
    return "&".join(parts)
