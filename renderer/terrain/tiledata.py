"""What every tile source returns: the encoded height tile and, where there is one, the ortho photo."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geo import TileId
from .heights import decode_heights


@dataclass(frozen=True, eq=False)
class TileData:
    """``height_rgb``: uint8 (65, 65, 3) in the original encoding (legacy 64 x 64 allowed), or None
    for an empty tile (404, outside the data).  ``ortho``: uint8 RGB (256, 256, 3) or None.
    ``valid``: bool (65, 65), False where a height was extrapolated over nodata; None = all real.
    """

    tile: TileId
    height_rgb: np.ndarray | None = None
    ortho: np.ndarray | None = None
    valid: np.ndarray | None = None

    @property
    def empty(self) -> bool:
        return self.height_rgb is None

    def heights_m(self) -> np.ndarray:
        """Decoded heights in metres, float32, row 0 = north.  Empty tiles raise LookupError."""
        if self.height_rgb is None:
            raise LookupError(f"tile {self.tile} is empty")
        return decode_heights(self.height_rgb)

    @property
    def valid_fraction(self) -> float:
        if self.height_rgb is None:
            return 0.0
        return 1.0 if self.valid is None else float(np.mean(self.valid))
