"""Images for publishing: the data attribution in a corner, labelled contact sheets.

Pillow's built-in bitmap font keeps this free of font files, so output is the same on every
machine (goldens stay stable).
"""

from __future__ import annotations

import math
import os

import numpy as np
from PIL import Image, ImageDraw, ImageFont

EMBEDDED_ELEVATION = "Elevation: matplotlib sample data (jacksboro_fault_dem)"
AUSTRIA_ELEVATION = "Elevation: Austrian open government data (CC BY 4.0)"
ORTHO_ATTRIBUTION = "Orthophotos: basemap.at (CC BY 4.0)"
_PAD = 3


def _font():
    return ImageFont.load_default()


def attribution_lines(source, albedo_kinds=()) -> list[str]:
    """What the data requires to be credited, from the tile source (and whether ortho was drawn)."""
    name = getattr(source, "name", "") or ""
    heights = getattr(source, "heights", None)  # a CombinedTileSource: look at its height part
    base = getattr(heights, "name", name) if heights is not None else name
    if "jacksboro" in base:
        lines = [EMBEDDED_ELEVATION]
    elif "austria" in base.lower() or "alpinemaps" in base or "alpine" in base.lower():
        lines = [AUSTRIA_ELEVATION]
    else:
        lines = [f"Elevation: {os.path.basename(base.split(' ', 1)[-1]) or base}"]
    if "ortho" in albedo_kinds:
        lines.append(ORTHO_ATTRIBUTION)
    return lines


def _text_box(draw: ImageDraw.ImageDraw, text: str) -> tuple[int, int]:
    left, top, right, bottom = draw.textbbox((0, 0), text, font=_font())
    return right - left, bottom - top


def annotate(image: np.ndarray, lines, corner: str = "bottom_right") -> np.ndarray:
    """``lines`` in a corner on a dark translucent box; returns a new (H, W, 3) uint8 array."""
    lines = [str(line) for line in lines if line]
    if not lines:
        return image
    img = Image.fromarray(np.ascontiguousarray(image)).convert("RGBA")
    overlay = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(overlay)
    sizes = [_text_box(draw, line) for line in lines]
    line_h = max(h for _, h in sizes) + 2
    box_w = max(w for w, _ in sizes) + 2 * _PAD
    box_h = line_h * len(lines) + 2 * _PAD
    x = img.width - box_w if corner.endswith("right") else 0
    y = img.height - box_h if corner.startswith("bottom") else 0
    draw.rectangle((x, y, x + box_w, y + box_h), fill=(0, 0, 0, 140))
    for i, line in enumerate(lines):
        draw.text((x + _PAD, y + _PAD + i * line_h), line, fill=(255, 255, 255, 255), font=_font())
    return np.asarray(Image.alpha_composite(img, overlay).convert("RGB"))


def contact_sheet(images: list[np.ndarray], labels: list[str], columns: int | None = None,
                  footer: list[str] = ()) -> np.ndarray:
    """Equal-sized images in a grid, each labelled in its top-left corner; ``footer`` lines
    (the attribution) in the sheet's bottom-right corner."""
    if not images:
        raise ValueError("contact sheet needs at least one image")
    h, w = images[0].shape[:2]
    columns = columns or min(len(images), 5)
    rows = math.ceil(len(images) / columns)
    sheet = np.zeros((rows * h, columns * w, 3), np.uint8)
    for i, (image, label) in enumerate(zip(images, labels)):
        r, c = divmod(i, columns)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = annotate(image, [label], "top_left")
    return annotate(sheet, footer) if footer else sheet


def save_png(image: np.ndarray, path) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    Image.fromarray(np.ascontiguousarray(image)).save(path, format="PNG")
