"""The three std140 uniform buffers (shared_config, camera_config, shadow_config) on the GPU.

Bytes come from the meta-compiler's declarations (``scene.ubo_blocks``), packed by
``UniformBlock.pack``; each buffer sits at its block's binding point (0, 1, 2).  Buffer
bindings are context state and survive relinks; the block -> binding index is program state,
which the program cache sets on every new program.
"""

from __future__ import annotations

from typing import Mapping

from shaderkit.renderer.scene.ubo_blocks import CAMERA_CONFIG, SHADOW_CONFIG, SHARED_CONFIG, TERRAIN_BLOCKS


class UniformBuffers:
    def __init__(self, ctx, blocks=TERRAIN_BLOCKS):
        self.ctx = ctx
        self.blocks = {b.name: b for b in blocks}
        self.buffers = {b.name: ctx.buffer(b.pack()) for b in blocks}
        self.values: dict[str, dict] = {b.name: {} for b in blocks}

    def update(self, name: str, values: Mapping) -> bytes:
        """Pack ``values`` (missing fields take the declaration's defaults) and upload."""
        block = self.blocks[name]
        data = block.pack(values)
        self.buffers[name].write(data)
        self.values[name] = dict(values)
        return data

    def bind(self) -> None:
        for name, block in self.blocks.items():
            self.buffers[name].bind_to_uniform_block(block.binding)

    def read(self, name: str) -> dict:
        return self.blocks[name].unpack(self.buffers[name].read())

    def release(self) -> None:
        for buffer in self.buffers.values():
            buffer.release()


__all__ = ["UniformBuffers", "SHARED_CONFIG", "CAMERA_CONFIG", "SHADOW_CONFIG"]
