"""What a frame renders: overlays by name, shading switches, and how they map to the two places
a setting lives: variant axes (``shaders/programs.toml``, compiled in) and ``shared_config``
fields (the UBO, kept in step so either kind of shader reads the same scene).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from .errors import UsageError

# name -> OVERLAY_MODE (REFERENCE.md section 6)
OVERLAYS = {
    "none": 0, "normals": 1, "tiles": 2, "zoom": 3, "vertex_id": 4, "vertex_height": 5,
    "decoded_normals": 100, "steepness": 101, "ssao": 102, "shadow_cascades": 103,
}
OVERLAY_NAMES = {v: k for k, v in OVERLAYS.items()}
CURTAIN_MODES = {"off": 0, "normal": 1, "highlight": 2, "hide_surface": 3}
SORT_MODES = ("sw_corner", "nearest", "off")
SSAO_KERNELS = (8, 16, 32, 64)


def parse_overlay(text) -> int:
    """An overlay name or its number -> OVERLAY_MODE; UsageError listing the valid names."""
    key = str(text).strip().lower().replace("-", "_")
    if key in OVERLAYS:
        return OVERLAYS[key]
    if key.isdigit() and int(key) in OVERLAY_NAMES:
        return int(key)
    valid = ", ".join(f"{n} ({v})" for n, v in OVERLAYS.items())
    raise UsageError(f"unknown overlay {text!r}; valid overlays: {valid}, or 'all'")


@dataclass(frozen=True)
class RenderSettings:
    overlay: int = 0
    overlay_postshading: bool = False
    overlay_strength: float = 0.5
    normal_mode: int = 1               # 0 per fragment, 1 per vertex
    curtain_mode: int = 1
    octahedral_encoder: int = 1        # the manifest's default: the correct encoder
    phong: bool = True                 # the UBO default is 0; unlit relief shows nothing
    ssao: bool = False
    ssao_kernel: int = 32
    ssao_blur: int = 1                 # 0..2
    csm: bool = False
    shadow_cascades: int = 4
    shadow_map_size: int = 4096
    height_lines: bool = False
    quality: float = 0.5               # permissible screen-space error 1 / quality px
    sort: str = "sw_corner"            # "off" draws in a seeded random order
    max_tiles: int = 4096
    sun_light_dir: tuple | None = None  # None keeps the UBO default
    conf: dict = field(default_factory=dict)  # further shared_config overrides

    def __post_init__(self):
        if self.overlay not in OVERLAY_NAMES:
            raise UsageError(f"overlay mode {self.overlay} is not one of {sorted(OVERLAY_NAMES)}")
        if self.normal_mode not in (0, 1):
            raise UsageError(f"normal mode must be 0 or 1, got {self.normal_mode}")
        if self.curtain_mode not in CURTAIN_MODES.values():
            raise UsageError(f"curtain mode must be 0..3, got {self.curtain_mode}")
        if self.ssao_kernel not in SSAO_KERNELS:
            raise UsageError(f"SSAO kernel must be one of {SSAO_KERNELS}, got {self.ssao_kernel}")
        if not 1 <= self.shadow_cascades <= 4:
            raise UsageError(f"shadow cascades must be 1..4, got {self.shadow_cascades}")
        if not 16 <= self.shadow_map_size <= 8192:
            raise UsageError(f"shadow map size must be 16..8192, got {self.shadow_map_size}")
        if not (isinstance(self.quality, (int, float)) and math.isfinite(self.quality)
                and 0.0 < self.quality <= 16.0):
            raise UsageError(f"quality must be a number in (0, 16], got {self.quality!r}")
        if self.sort not in SORT_MODES:
            raise UsageError(f"unknown sort {self.sort!r}; valid: {', '.join(SORT_MODES)}")

    def replace(self, **changes) -> "RenderSettings":
        return dataclasses.replace(self, **changes)

    def for_overlay(self, overlay: int) -> "RenderSettings":
        """The overlay plus what it needs to show anything: 102 needs SSAO, 103 shadows."""
        return self.replace(overlay=overlay, ssao=self.ssao or overlay == 102,
                            csm=self.csm or overlay == 103)

    @property
    def overlay_name(self) -> str:
        return OVERLAY_NAMES[self.overlay]

    def axis_values(self) -> dict[str, int]:
        """One value per manifest axis (a frame uses one value per axis for all programs)."""
        return {
            "OVERLAY_MODE": self.overlay, "OVERLAY_POSTSHADING": int(self.overlay_postshading),
            "NORMAL_MODE": self.normal_mode, "CURTAIN_MODE": self.curtain_mode,
            "OCTAHEDRAL_ENCODER": self.octahedral_encoder, "SSAO_ENABLED": int(self.ssao),
            "SSAO_KERNEL_SIZE": self.ssao_kernel, "CSM_ENABLED": int(self.csm),
            "SHADOW_CASCADES": self.shadow_cascades, "HEIGHT_LINES": int(self.height_lines),
        }

    def shared_config(self) -> dict:
        """shared_config values: the same scene for variant and UBO-branching shaders."""
        values = {
            "overlay_mode": self.overlay, "overlay_postshading_enabled": int(self.overlay_postshading),
            "overlay_strength": self.overlay_strength, "normal_mode": self.normal_mode,
            "phong_enabled": int(self.phong), "ssao_enabled": int(self.ssao),
            "ssao_kernel": self.ssao_kernel, "ssao_blur_kernel_size": self.ssao_blur,
            "csm_enabled": int(self.csm), "height_lines_enabled": int(self.height_lines),
            "curtain_settings": (float(self.curtain_mode), 0.0, 150.0, 0.0),
        }
        if self.sun_light_dir is not None:
            values["sun_light_dir"] = tuple(self.sun_light_dir)
        values.update(self.conf)
        return values
