"""std140 uniform blocks from one Python declaration: layout, byte packing, GLSL text.

    UniformBlock(name, instance, binding, [Field(...), ...])
        |-- layout() / size      std140 offsets, sizes, array strides (no GL needed)
        |-- pack(values)         bytes for a uniform buffer; unpack(bytes) for read-back
        '-- render_block_glsl()  `layout(std140) uniform name { ... } instance;` via jinja2
              '-- write_block_headers(blocks, dir) -> dir/<name>.glsl (only when changed)

Matrices are given and returned in maths notation, ``value[row][col]`` (numpy's ``M[r, c]``),
and stored column-major, so GLSL's ``m[c][r]`` equals ``value[r][c]``.
"""

from __future__ import annotations

import difflib
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, NamedTuple

import jinja2
import numpy as np

from .errors import UsageError

_TEMPLATES = Path(__file__).parent / "templates"
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_F32_MAX = float(np.finfo(np.float32).max)
_INT_RANGE = {"int": (-(2**31), 2**31 - 1), "uint": (0, 2**32 - 1), "bool": (0, 1)}
_DTYPE = {"float": np.dtype("<f4"), "int": np.dtype("<i4"), "uint": np.dtype("<u4"),
          "bool": np.dtype("<u4")}  # std140 stores bool as a 32-bit 0/1
_PREFIX = {"": "float", "i": "int", "u": "uint", "b": "bool"}
_KEYWORDS = frozenset("""
    attribute const uniform varying buffer shared layout centroid flat smooth noperspective
    patch sample break continue do for while switch case default if else subroutine in out
    inout true false invariant precise discard return struct void lowp mediump highp precision
    float int uint bool double common partition active asm class union enum typedef template
    this resource goto inline noinline public static extern external interface long short half
    fixed unsigned superp input output filter sizeof cast namespace using
""".split())


@dataclass(frozen=True)
class GlslType:
    """A std140 member type: ``columns`` vectors of ``rows`` components of ``base``."""

    name: str
    base: str       # float | int | uint | bool
    columns: int    # 1 unless a matrix
    rows: int       # components per column (1 for scalars)
    is_matrix: bool

    @property
    def base_alignment(self) -> int:
        if self.is_matrix:
            return 16
        return {1: 4, 2: 8}.get(self.rows, 16)  # the vec3 trap: vec3 aligns like vec4

    @property
    def value_shape(self) -> tuple[int, ...]:
        if self.is_matrix:
            return (self.rows, self.columns)  # maths notation: rows first
        return (self.rows,) if self.rows > 1 else ()


def _type_table() -> dict[str, GlslType]:
    table = {b: GlslType(b, b, 1, 1, False) for b in _PREFIX.values()}
    for prefix, base in _PREFIX.items():
        for n in (2, 3, 4):
            table[f"{prefix}vec{n}"] = GlslType(f"{prefix}vec{n}", base, 1, n, False)
    for c in (2, 3, 4):
        table[f"mat{c}"] = GlslType(f"mat{c}", "float", c, c, True)
        for r in (2, 3, 4):
            table[f"mat{c}x{r}"] = GlslType(f"mat{c}x{r}", "float", c, r, True)
    return table


TYPES: Mapping[str, GlslType] = _type_table()


def _check_identifier(kind: str, name: Any) -> None:
    if not isinstance(name, str) or not _IDENT.match(name):
        raise UsageError(f"{kind} {name!r} is not a GLSL identifier")
    if name.startswith("gl_") or "__" in name or name in _KEYWORDS or name in TYPES:
        raise UsageError(f"{kind} {name!r} is reserved in GLSL")


def _clean_doc(where: str, doc: str) -> str:
    # Docs land in `//` comments: one line, ASCII (GLSL ES), no trailing `\` continuation.
    text = " ".join(str(doc).split()).rstrip("\\").rstrip()
    if not text.isascii():
        raise UsageError(f"{where}: doc must be ASCII (it becomes a GLSL comment): {doc!r}")
    return text


def _freeze(value: Any) -> Any:
    return tuple(_freeze(v) for v in value) if isinstance(value, list) else value


@dataclass(frozen=True)
class Field:
    """One block member. ``default=None`` means zeros; ``array`` is an element count or None."""

    name: str
    type: str
    array: int | None = None
    default: Any = None
    doc: str = ""

    def __post_init__(self) -> None:
        if isinstance(self.default, np.ndarray):  # arrays would make Field == elementwise
            object.__setattr__(self, "default", _freeze(self.default.tolist()))
        _check_identifier("field name", self.name)
        if self.type not in TYPES:
            raise UsageError(f"field {self.name!r}: unsupported type {self.type!r}; "
                             f"supported: {', '.join(TYPES)}")
        if self.array is not None and (isinstance(self.array, bool)
                                       or not isinstance(self.array, int) or self.array < 1):
            raise UsageError(f"field {self.name!r}: array size must be a positive int, "
                             f"got {self.array!r}")

    @property
    def glsl_type(self) -> GlslType:
        return TYPES[self.type]

    @property
    def count(self) -> int:
        return self.array or 1

    @property
    def value_shape(self) -> tuple[int, ...]:
        lead = (self.array,) if self.array is not None else ()
        return lead + self.glsl_type.value_shape

    @property
    def matrix_stride(self) -> int:
        """Bytes between matrix columns (std140: 16), 0 for non-matrices, as GL reports it."""
        return 16 if self.glsl_type.is_matrix else 0

    @property
    def declaration(self) -> str:
        """The GLSL member text without ``;``; explicit ``highp`` so ES stages agree on it."""
        precision = "" if self.glsl_type.base == "bool" else "highp "
        suffix = f"[{self.array}]" if self.array is not None else ""
        return f"{precision}{self.type} {self.name}{suffix}"


class MemberLayout(NamedTuple):
    name: str
    offset: int   # bytes from the block start
    size: int     # bytes occupied, padding of arrays and matrix columns included
    stride: int   # array stride (0 for non-arrays, as GL's UNIFORM_ARRAY_STRIDE)


def _round_up(value: int, multiple: int) -> int:
    return -(-value // multiple) * multiple


def std140_layout(fields: Iterable[Field]) -> tuple[list[MemberLayout], int]:
    """Offsets per std140 rules (GL 4.6 spec 7.6.2.2) and the block size rounded up to 16."""
    members, cursor = [], 0
    for f in fields:
        t = f.glsl_type
        if f.array is None and not t.is_matrix:
            align, size, stride = t.base_alignment, 4 * t.rows, 0
        else:
            # Arrays and matrix columns: every element/column is rounded up to a vec4.
            element = 16 * t.columns
            align, size = 16, element * f.count
            stride = element if f.array is not None else 0
        offset = _round_up(cursor, align)
        members.append(MemberLayout(f.name, offset, size, stride))
        cursor = offset + size
    return members, _round_up(cursor, 16)


class UniformBlock:
    """An immutable std140 block declaration: ``layout(std140) uniform name { ... } instance;``.

    ``binding`` is metadata for the renderer: GLSL 330 / ES 3.00 cannot declare it.
    """

    def __init__(self, name: str, instance: str, binding: int, fields: Iterable[Field],
                 *, doc: str = ""):
        _check_identifier("block name", name)
        _check_identifier("instance name", instance)
        if isinstance(binding, bool) or not isinstance(binding, int) or binding < 0:
            raise UsageError(f"block {name!r}: binding must be an int >= 0, got {binding!r}")
        self._fields = tuple(fields)
        if not self._fields or not all(isinstance(f, Field) for f in self._fields):
            raise UsageError(f"block {name!r}: fields must be a non-empty sequence of Field")
        seen: set[str] = set()
        for f in self._fields:
            if f.name in seen:
                raise UsageError(f"block {name!r}: duplicate field {f.name!r}")
            seen.add(f.name)
        self._name, self._instance, self._binding = name, instance, binding
        self._doc = _clean_doc(f"block {name!r}", doc)
        for f in self._fields:
            _clean_doc(f"{name}.{f.name}", f.doc)
        self._layout, self._size = std140_layout(self._fields)
        self._by_name = {f.name: (f, m) for f, m in zip(self._fields, self._layout)}
        self._defaults = {f.name: self._coerce(f, np.zeros(f.value_shape, np.int64)
                                               if f.default is None else f.default)
                          for f in self._fields}

    name = property(lambda self: self._name)
    instance = property(lambda self: self._instance)
    binding = property(lambda self: self._binding)
    doc = property(lambda self: self._doc)
    fields = property(lambda self: self._fields)
    size = property(lambda self: self._size, doc="Block size in bytes (a multiple of 16).")

    def __repr__(self) -> str:
        return (f"UniformBlock({self._name!r}, instance={self._instance!r}, "
                f"binding={self._binding}, fields={len(self._fields)}, size={self._size})")

    def layout(self) -> list[MemberLayout]:
        return list(self._layout)

    def field(self, name: str) -> Field:
        return self._lookup(name)[0]

    def offset(self, name: str) -> int:
        return self._lookup(name)[1].offset

    def _lookup(self, name: str) -> tuple[Field, MemberLayout]:
        try:
            return self._by_name[name]
        except (KeyError, TypeError):
            close = difflib.get_close_matches(str(name), self._by_name, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise UsageError(f"block {self._name!r} has no field {name!r}{hint}") from None

    def defaults(self) -> dict[str, Any]:
        """Every field's default, in the notation ``unpack`` returns."""
        return self.unpack(self.pack())

    def pack(self, values: Mapping[str, Any] | None = None, *, allow_nan: bool = False) -> bytes:
        """The block's bytes; fields missing from ``values`` take their defaults."""
        values = {} if values is None else values
        if not isinstance(values, Mapping):
            raise UsageError(f"block {self._name!r}: values must be a mapping of field names")
        for key in values:
            self._lookup(key)
        buffer = np.zeros(self._size, np.uint8)
        for f, member in zip(self._fields, self._layout):
            data = (self._coerce(f, values[f.name], allow_nan) if f.name in values
                    else self._defaults[f.name])
            self._view(buffer, f, member)[...] = data
        return buffer.tobytes()

    def unpack(self, data: bytes | bytearray | memoryview) -> dict[str, Any]:
        """Field values read from block bytes (e.g. a buffer read back from the GPU)."""
        raw = np.frombuffer(data, np.uint8)
        if raw.size != self._size:
            raise UsageError(f"block {self._name!r}: expected {self._size} bytes, "
                             f"got {raw.size}")
        out: dict[str, Any] = {}
        for f, member in zip(self._fields, self._layout):
            stored = self._view(raw, f, member)
            if f.glsl_type.base == "bool":
                stored = stored != 0
            value = stored.copy()
            if f.glsl_type.is_matrix:
                value = np.swapaxes(value, -1, -2)  # column-major -> value[row][col]
            value = value.reshape(f.value_shape)
            out[f.name] = value.item() if value.ndim == 0 else value
        return out

    @staticmethod
    def _view(buffer: np.ndarray, f: Field, member: MemberLayout) -> np.ndarray:
        t = f.glsl_type
        return np.ndarray((f.count, t.columns, t.rows), dtype=_DTYPE[t.base], buffer=buffer,
                          offset=member.offset,
                          strides=(member.stride or 16, 16, 4))

    def _coerce(self, f: Field, value: Any, allow_nan: bool = False) -> np.ndarray:
        """``value`` checked against ``f`` and shaped (count, columns, rows) in storage order."""
        where = f"{self._name}.{f.name}"
        t = f.glsl_type
        spelled = f"{f.type}[{f.array}]" if f.array is not None else f.type
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError) as err:  # ragged nesting, odd objects
            raise UsageError(f"{where}: cannot read {value!r} as {spelled}: {err}") from None
        kind = arr.dtype.kind
        if t.base == "float":
            if kind not in "iuf":
                raise UsageError(f"{where}: expected numbers for {spelled}, got {arr.dtype} "
                                 f"({value!r})")
        elif t.base == "bool":
            if kind not in "biu":
                raise UsageError(f"{where}: expected bools for {spelled}, got {arr.dtype} "
                                 f"({value!r})")
        elif kind not in "iu":
            raise UsageError(f"{where}: expected integers for {spelled}, got {arr.dtype} "
                             f"({value!r})")
        if arr.shape != f.value_shape:
            raise UsageError(f"{where}: expected shape {f.value_shape} for {spelled}, "
                             f"got {arr.shape}")
        if t.base == "float":
            wide = arr.astype(np.float64)
            if not allow_nan and np.isnan(wide).any():
                raise UsageError(f"{where}: NaN in {value!r} (pass allow_nan=True to allow it)")
            if (np.isfinite(wide) & (np.abs(wide) > _F32_MAX)).any():
                raise UsageError(f"{where}: {value!r} is out of float32 range")
            stored = wide.astype(_DTYPE["float"])
        else:
            low, high = _INT_RANGE[t.base]
            if arr.size and (arr.min() < low or arr.max() > high):
                raise UsageError(f"{where}: {value!r} is out of {t.base} range "
                                 f"[{low}, {high}]")
            stored = arr.astype(_DTYPE[t.base])
        if t.is_matrix:
            stored = np.swapaxes(stored, -1, -2)  # value[row][col] -> column-major
        return stored.reshape(f.count, t.columns, t.rows)


# --- GLSL text --------------------------------------------------------------------------

def create_template_environment() -> jinja2.Environment:
    """The jinja2 environment for shaderkit's templates: a missing variable is an error."""
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(_TEMPLATES),
        undefined=jinja2.StrictUndefined,
        autoescape=False,  # GLSL, not HTML
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def header_guard(block: UniformBlock) -> str:
    return f"SHADERKIT_UBO_{block.name.upper()}_GLSL"


def render_block_glsl(block: UniformBlock, env: jinja2.Environment | None = None) -> str:
    """The block's GLSL header text (include guard, comments, one member per line)."""
    env = env or create_template_environment()
    wheres = []
    for f, m in zip(block.fields, block.layout()):
        if f.array is not None:
            wheres.append(f"{m.offset} (stride {m.stride})")
        elif f.glsl_type.is_matrix:
            wheres.append(f"{m.offset} ({f.glsl_type.columns} columns of {f.matrix_stride})")
        else:
            wheres.append(str(m.offset))
    column = max(map(len, wheres))
    docs = [_clean_doc(f.name, f.doc) for f in block.fields]
    members = [{"declaration": f.declaration + ";",
                "comment": f"{where.ljust(column)}  {doc}" if doc else where}
               for f, where, doc in zip(block.fields, wheres, docs)]
    return env.get_template("ubo_block.glsl.j2").render(
        block=block, guard=header_guard(block), members=members,
        width=max(len(m["declaration"]) for m in members))


def header_filename(block: UniformBlock) -> str:
    return f"{block.name}.glsl"


def write_block_headers(blocks: Iterable[UniformBlock], out_dir: str | os.PathLike,
                        env: jinja2.Environment | None = None) -> list[Path]:
    """Write ``out_dir/<name>.glsl`` per block; returns the files whose content changed.

    An unchanged file is left alone (file watchers see no no-op save); changed ones are
    replaced atomically, so a watcher never reads half a header.
    """
    env = env or create_template_environment()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    blocks = list(blocks)
    names = [b.name for b in blocks]
    if len(set(names)) != len(names):
        raise UsageError(f"two blocks share a name: {sorted(names)}")
    changed = []
    for block in blocks:
        path = out / header_filename(block)
        text = render_block_glsl(block, env)
        try:
            if path.read_text(encoding="utf-8") == text:
                continue
        except FileNotFoundError:
            pass
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=out)
        try:
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
                handle.write(text)
            os.chmod(tmp, 0o644)  # mkstemp's 0600 would make headers private
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        changed.append(path)
    return changed
