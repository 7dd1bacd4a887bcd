"""The ground truth's disk cache: arrays per (scene, view, sun, radius, K), exact round trip."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from shaderkit.renderer.errors import UsageError


def _canonical(value):
    """JSON-able, exact form of a key part (floats by repr, arrays by content hash)."""
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, (float, np.generic)):
        return repr(float(value)) if isinstance(value, (float, np.floating)) else _canonical(value.item())
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        return {"array": hashlib.sha256(a.tobytes()).hexdigest(), "shape": list(a.shape), "dtype": a.dtype.str}
    if isinstance(value, (tuple, list)):
        return [_canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    if all(hasattr(value, name) for name in ("position", "target", "viewport", "fov_deg")):  # a Camera
        return {"camera": _canonical([value.position, value.target, list(value.viewport), float(value.fov_deg),
                                      float(value.near), float(value.far)])}
    raise UsageError(f"cannot use {type(value).__name__} in a ground-truth cache key")


class GroundTruthCache:
    """Arrays per (scene id, view, sun, radius, K) as ``<hash>.npz`` under ``directory``; exact round trip."""

    def __init__(self, directory):
        self.directory = Path(directory)

    @staticmethod
    def key_text(scene_id, view, sun, radius, directions) -> str:
        parts = {"scene": scene_id, "view": view, "sun": sun, "radius": radius, "directions": directions}
        return json.dumps(_canonical(parts), sort_keys=True, separators=(",", ":"))

    def path(self, key_text: str) -> Path:
        return self.directory / f"{hashlib.sha256(key_text.encode()).hexdigest()[:32]}.npz"

    def load(self, key_text: str) -> dict[str, np.ndarray] | None:
        if not self.path(key_text).is_file():
            return None
        with np.load(self.path(key_text), allow_pickle=False) as data:
            if "__key__" not in data.files or str(data["__key__"]) != key_text:
                return None  # a hash collision or a foreign file: recompute
            return {k: data[k] for k in data.files if k != "__key__"}

    def store(self, key_text: str, arrays: dict[str, np.ndarray]) -> Path:
        if "__key__" in arrays:
            raise UsageError("'__key__' is reserved in ground-truth cache entries")
        self.directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.directory, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez_compressed(f, __key__=np.array(key_text), **{k: np.asarray(v) for k, v in arrays.items()})
            os.replace(tmp, self.path(key_text))  # readers never see half a file
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return self.path(key_text)

    def get_or_compute(self, scene_id, view, sun, radius, directions,
                       compute: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        key = self.key_text(scene_id, view, sun, radius, directions)
        cached = self.load(key)
        if cached is None:
            cached = {k: np.asarray(v) for k, v in compute().items()}
            self.store(key, cached)
        return cached
