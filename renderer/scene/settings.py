"""What a frame renders: overlays by name, shading switches, and how they map to the two places
a setting lives: variant axes (``shaders/programs.toml``, compiled in) and ``shared_config``
fields (the UBO, kept in step so either kind of shader reads the same scene).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from shaderkit.renderer.errors import UsageError

# name -> OVERLAY_MODE (REFERENCE.md section 6)
OVERLAYS = {
    "none": 0, "normals": 1, "tiles": 2, "zoom": 3, "vertex_id": 4, "vertex_height": 5,
    "decoded_normals": 100, "steepness": 101, "ssao": 102, "shadow_cascades": 103,
}
OVERLAY_NAMES = {v: k for k, v in OVERLAYS.items()}
CURTAIN_MODES = {"off": 0, "normal": 1, "highlight": 2, "hide_surface": 3}
SORT_MODES = ("sw_corner", "nearest", "off")
SSAO_KERNELS = (8, 16, 32, 64)
SSAO_METHODS = {"kernel": 0, "horizon": 1}
SHADOW_RAY_STEPS = (32, 64, 128)
HEIGHT_LINE_MODES = {"off": 0, "original": 1, "true": 2}
# named effect setups (``render --ssao NAME`` / ``--shadows NAME``): the original, its bugs fixed,
# and the measured best alternative (benchmarks/RESULTS.md, bench effects)
SSAO_SETUPS = {
    "original": {},
    "fixed": {"ssao_blur_fix": True, "ssao_sample_guard": True, "ssao_blur_sky": True},
    "horizon": {"ssao_method": "horizon", "ssao_kernel": 16, "ssao_half_res": True, "ssao_blur_fix": True,
                "ssao_blur_sky": True},
}
SHADOW_SETUPS = {
    "original": {"csm": True},
    "fixed": {"csm": True, "csm_far_fix": True, "csm_horizon_fix": True, "csm_bias_fix": True,
              "csm_skip_empty": True},
    "raymarch": {"raymarch_shadows": True, "heightmap_size": 1024},
}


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
    distance_encoding: int = 0         # read-back code: 0 the original's log32, 1 float32 bits
    phong: bool = True                 # the UBO default is 0; unlit relief shows nothing
    ssao: bool = False
    ssao_kernel: int = 32
    ssao_blur: int = 1                 # 0..2
    ssao_blur_fix: bool = False        # the original swaps the blur directions' scaling
    ssao_method: str = "kernel"        # "kernel" (the original) or "horizon" (slices about world up)
    ssao_sample_falloff: bool = False  # fewer kernel samples with distance
    ssao_half_res: bool = False        # half resolution + depth-aware upsampling
    ssao_sample_guard: bool = False    # kernel: skip off-screen/behind samples, sky unoccluded, tangent-plane test
    ssao_blur_sky: bool = False        # the blur gives sky texels weight 0 (the original blurs them in)
    ssao_horizon_refine: bool = False  # horizon: refine each slice's best step (sharp rims)
    csm: bool = False
    shadow_cascades: int = 4
    shadow_map_size: int = 4096
    csm_far_fix: bool = False          # the original fades to shadowed from 55 km, all shadowed beyond 100 km
    csm_horizon_fix: bool = False      # True: sun below the horizon shadows all (the original lets the map decide)
    csm_bias_fix: bool = False         # True: receiver-plane bias per PCF tap (the original: acne at a low sun)
    csm_skip_empty: bool = False       # draw only cascades that hold visible tiles
    raymarch_shadows: bool = False     # ray march the height tiles in compose (replaces csm)
    shadow_ray_steps: int = 64
    heightmap_size: int = 2048         # texels per side of the ray-marched heightmap
    shadow_readout: bool = False       # debug: compose writes (shadow, shadow, 1) on terrain, 0 on sky
    compact_gbuffer: bool = False      # positions from reverse-Z D32F depth, no RGBA32F target
    height_lines: int = 0              # 0 off, 1 the original's, 2 true metres (HEIGHT_LINES)
    height_lines_interval: float = 100.0   # true metres between lines (2 only)
    height_lines_major_every: int = 5      # every n-th line is major, twice as wide (2 only)
    height_lines_width_px: float = 1.5     # line width in pixels (2 only)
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
        if self.ssao_method not in SSAO_METHODS:
            raise UsageError(f"unknown SSAO method {self.ssao_method!r}; valid: {', '.join(SSAO_METHODS)}")
        if self.shadow_ray_steps not in SHADOW_RAY_STEPS:
            raise UsageError(f"shadow ray steps must be one of {SHADOW_RAY_STEPS}, got {self.shadow_ray_steps}")
        if not 64 <= self.heightmap_size <= 8192:
            raise UsageError(f"heightmap size must be 64..8192, got {self.heightmap_size}")
        if not 1 <= self.shadow_cascades <= 4:
            raise UsageError(f"shadow cascades must be 1..4, got {self.shadow_cascades}")
        if not 16 <= self.shadow_map_size <= 8192:
            raise UsageError(f"shadow map size must be 16..8192, got {self.shadow_map_size}")
        if not (isinstance(self.quality, (int, float)) and math.isfinite(self.quality)
                and 0.0 < self.quality <= 16.0):
            raise UsageError(f"quality must be a number in (0, 16], got {self.quality!r}")
        if int(self.height_lines) not in HEIGHT_LINE_MODES.values():
            raise UsageError(f"height lines must be 0, 1 or 2, got {self.height_lines!r}")
        if not (math.isfinite(self.height_lines_interval) and self.height_lines_interval > 0
                and self.height_lines_major_every >= 1 and 1.0 <= self.height_lines_width_px <= 16.0):
            raise UsageError("height lines: interval must be > 0 m, major-every >= 1, width 1..16 px")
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
            "DISTANCE_ENCODING": self.distance_encoding,
            "SSAO_KERNEL_SIZE": self.ssao_kernel, "CSM_ENABLED": int(self.csm),
            "SHADOW_CASCADES": self.shadow_cascades, "HEIGHT_LINES": int(self.height_lines),
            "SSAO_BLUR_FIX": int(self.ssao_blur_fix), "SSAO_METHOD": SSAO_METHODS[self.ssao_method],
            "SSAO_SAMPLE_FALLOFF": int(self.ssao_sample_falloff), "SSAO_RESOLUTION": 2 if self.ssao_half_res else 1,
            "CSM_FAR_FIX": int(self.csm_far_fix),
            "CSM_HORIZON_FIX": int(self.csm_horizon_fix), "CSM_BIAS_FIX": int(self.csm_bias_fix),
            "SHADOW_RAYMARCH": int(self.raymarch_shadows),
            "SHADOW_RAY_STEPS": self.shadow_ray_steps, "POSITION_FROM_DEPTH": int(self.compact_gbuffer),
            "SSAO_SAMPLE_GUARD": int(self.ssao_sample_guard), "SSAO_BLUR_SKY": int(self.ssao_blur_sky),
            "SSAO_HORIZON_REFINE": int(self.ssao_horizon_refine),
        }

    def height_line_uniforms(self) -> dict:
        """Uniforms of compose's HEIGHT_LINES 2 (no UBO field: the original has none)."""
        return {"height_lines_interval": float(self.height_lines_interval),
                "height_lines_major_every": float(self.height_lines_major_every),
                "height_lines_width_px": float(self.height_lines_width_px)}

    def shared_config(self) -> dict:
        """shared_config values: the same scene for variant and UBO-branching shaders."""
        values = {
            "overlay_mode": self.overlay, "overlay_postshading_enabled": int(self.overlay_postshading),
            "overlay_strength": self.overlay_strength, "normal_mode": self.normal_mode,
            "phong_enabled": int(self.phong), "ssao_enabled": int(self.ssao),
            "ssao_kernel": self.ssao_kernel, "ssao_blur_kernel_size": self.ssao_blur,
            "csm_enabled": int(self.csm), "height_lines_enabled": int(bool(self.height_lines)),
            "curtain_settings": (float(self.curtain_mode), 0.0, 150.0, 0.0),
        }
        if self.sun_light_dir is not None:
            values["sun_light_dir"] = tuple(self.sun_light_dir)
        values.update(self.conf)
        return values
