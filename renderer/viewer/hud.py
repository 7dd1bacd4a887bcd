"""Text over the picture: the HUD, the statistics and shader errors (the panel is imgui's).

Drawn with Pillow's built-in font (as ``contact_sheet`` draws the attribution), one character
per fixed-width cell so a compiler's caret stays under the column it points at.  The result
is one RGBA image (top row first) the window blends over the frame; it is redrawn only when
its text changes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont

CELL_W = 7
LINE_H = 12
PAD = 4
WHITE = (255, 255, 255, 255)
ERROR_FG = (255, 235, 235, 255)
ERROR_BG = (150, 0, 0, 215)
DARK_BG = (0, 0, 0, 150)
ANCHORS = ("top_left", "top_right", "bottom_left", "bottom_right", "bottom")


@functools.lru_cache(maxsize=1)
def _font():
    return ImageFont.load_default()


@dataclass(frozen=True)
class Block:
    lines: tuple
    anchor: str = "top_left"
    fg: tuple = WHITE
    bg: tuple = DARK_BG


def wrap(lines, columns: int) -> list[str]:
    """Lines cut to ``columns`` characters (continuations indented by two)."""
    out = []
    columns = max(columns, 8)
    for line in lines:
        line = str(line).expandtabs(4)
        while len(line) > columns:
            out.append(line[:columns])
            line = "  " + line[columns:]
        out.append(line)
    return out


def _draw_text(draw, x: int, y: int, text: str, fill) -> None:
    font = _font()
    for i, ch in enumerate(text):
        if ch != " ":
            draw.text((x + i * CELL_W, y), ch, fill=fill, font=font)


def render_overlay(size: tuple[int, int], blocks) -> np.ndarray:
    """(H, W, 4) uint8 RGBA, transparent where no block is; top row first.  Blocks of one corner
    stack away from it in order (``bottom`` spans the width and stacks upwards from the bottom)."""
    w, h = size
    image = Image.new("RGBA", (w, h), (0, 0, 0, 0))
    draw = ImageDraw.Draw(image)
    columns = max((w - 2 * PAD) // CELL_W, 8)
    offsets = {"top_left": 0, "top_right": 0, "bottom_left": 0, "bottom_right": 0}
    for block in blocks:
        lines = wrap(block.lines, columns)
        if not lines:
            continue
        full = block.anchor == "bottom"   # errors: at most half the window, the picture stays
        lines = lines[: max(((h // 2 if full else h) - 2 * PAD) // LINE_H, 1)]
        box_w = w if full else max(len(line) for line in lines) * CELL_W + 2 * PAD
        box_h = len(lines) * LINE_H + 2 * PAD
        corner = "bottom_left" if full else block.anchor
        x = w - box_w if corner.endswith("right") else 0
        if corner.startswith("bottom"):
            y = h - box_h - offsets[corner]
            if full:
                offsets["bottom_right"] += box_h
        else:
            y = offsets[corner]
        offsets[corner] += box_h
        draw.rectangle((x, y, x + box_w - 1, y + box_h - 1), fill=block.bg)
        for i, line in enumerate(lines):
            _draw_text(draw, x + PAD, y + PAD + i * LINE_H, line, block.fg)
    return np.asarray(image)
