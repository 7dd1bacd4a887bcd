"""The uber-shader baseline: tile and compose programs that branch on shared_config at run time
(the original's way), against which the meta-compiled variants are timed (``bench renderer``)
and checked to draw the same image (tests/renderer/test_pipeline.py).

The shader files live beside the benchmark (benchmarks/uber/); they are built from the project's
include files, so ``shader_root`` is searched for includes and ``screen_pass.vert``.
"""

from __future__ import annotations

from pathlib import Path


def uber_handles(cache, uber_dir, shader_root) -> dict:
    """{"tile": ..., "compose": ...} programs for ``Pipeline.overrides``, compiled ad hoc in ``cache``."""
    from shaderkit.preprocess import Preprocessor

    uber_dir, shaders = Path(uber_dir), Path(shader_root)
    pp = Preprocessor([str(shaders)])

    def unit(path, **defines):
        return pp.preprocess(str(path), target="gl330", defines=defines)

    tile = {"vertex": unit(uber_dir / "tile_uber.vert", CURTAIN_MODE=1),
            "fragment": unit(uber_dir / "tile_uber.frag", OCTAHEDRAL_ENCODER=1)}
    compose = {"vertex": unit(shaders / "screen_pass.vert"),
               "fragment": unit(uber_dir / "compose_uber.frag", OCTAHEDRAL_ENCODER=1)}
    return {"tile": cache.adhoc("tile_uber", tile), "compose": cache.adhoc("compose_uber", compose)}
