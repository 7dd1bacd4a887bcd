"""What a frame renders: overlays by name, shading switches, and how they map to the two places
a setting lives: variant axes (``shaders/programs.toml``, compiled in) and ``shared_config``
fields (the UBO, kept in step so either kind of shader reads the same scene).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

from shaderkit.programs import load_manifest
from shaderkit.renderer.errors import UsageError
from shaderkit.resources import bundled_manifest

# name -> OVERLAY_MODE (REFERENCE.md section 6)
OVERLAYS = {
    "none": 0, "normals": 1, "tiles": 2, "zoom": 3, "vertex_id": 4, "vertex_height": 5,
    "decoded_normals": 100, "steepness": 101, "ssao": 102, "shadow_cascades": 103,
}
OVERLAY_NAMES = {v: k for k, v in OVERLAYS.items()}
CURTAIN_MODES = {"off": 0, "normal": 1, "highlight": 2, "hide_surface": 3}
SORT_MODES = ("sw_corner", "nearest", "off")
SSAO_METHODS = {"kernel": 0, "horizon": 1}

# RenderSettings field <-> manifest axis: (field, field value -> axis value, axis value -> field value).
# The values an axis allows come from shaders/programs.toml, never from here.
_FLAG = (int, bool)
AXIS_FIELDS = {
    "OVERLAY_MODE": ("overlay", int, int), "OVERLAY_POSTSHADING": ("overlay_postshading",) + _FLAG,
    "NORMAL_MODE": ("normal_mode", int, int), "CURTAIN_MODE": ("curtain_mode", int, int),
    "OCTAHEDRAL_ENCODER": ("octahedral_encoder", int, int), "DISTANCE_ENCODING": ("distance_encoding", int, int),
    "SSAO_ENABLED": ("ssao",) + _FLAG, "SSAO_KERNEL_SIZE": ("ssao_kernel", int, int),
    "SSAO_BLUR_FIX": ("ssao_blur_fix",) + _FLAG,
    "SSAO_METHOD": ("ssao_method", SSAO_METHODS.__getitem__, {v: k for k, v in SSAO_METHODS.items()}.__getitem__),
    "SSAO_SAMPLE_FALLOFF": ("ssao_sample_falloff",) + _FLAG,
    "SSAO_RESOLUTION": ("ssao_half_res", lambda half: 2 if half else 1, lambda v: v == 2),
    "SSAO_SAMPLE_GUARD": ("ssao_sample_guard",) + _FLAG, "SSAO_BLUR_SKY": ("ssao_blur_sky",) + _FLAG,
    "SSAO_HORIZON_REFINE": ("ssao_horizon_refine",) + _FLAG,
    "CSM_ENABLED": ("csm",) + _FLAG, "SHADOW_CASCADES": ("shadow_cascades", int, int),
    "CSM_FAR_FIX": ("csm_far_fix",) + _FLAG, "CSM_HORIZON_FIX": ("csm_horizon_fix",) + _FLAG,
    "CSM_BIAS_FIX": ("csm_bias_fix",) + _FLAG, "SHADOW_RAYMARCH": ("raymarch_shadows",) + _FLAG,
    "SHADOW_RAY_STEPS": ("shadow_ray_steps", int, int), "POSITION_FROM_DEPTH": ("compact_gbuffer",) + _FLAG,
    "HEIGHT_LINES": ("height_lines", int, int), "FORWARD_SHADING": ("forward",) + _FLAG,
}
_LABELS = {"overlay": "overlay mode", "ssao_kernel": "SSAO kernel", "ssao_half_res": "SSAO half resolution",
           "csm": "CSM", "shadow_ray_steps": "shadow ray steps"}
PASS_AXES = ("SSAO_BLUR_DIRECTION",)   # set per pass by the pipeline, not by the scene


@functools.lru_cache(maxsize=1)
def scene_model():
    """The shipped manifest's constraints, toggles and variant sets (shaders/programs.toml)."""
    return load_manifest(str(bundled_manifest())).scenes


def set_names(group: str) -> tuple[str, ...]:
    """The variant sets of a group (``ssao``, ``shadows``, ``height_lines``), as the manifest lists them."""
    return tuple(s.name for s in scene_model().sets.values() if s.group == group)


def set_fields(group: str, name: str) -> dict:
    """A variant set as RenderSettings field values: its axes, then its runtime parameters."""
    model = scene_model()
    chosen = model.sets.get(f"{group}.{name}")
    if chosen is None:
        raise UsageError(f"unknown {group} set {name!r}; valid: {', '.join(set_names(group))}")
    fields = {AXIS_FIELDS[a][0]: AXIS_FIELDS[a][2](v) for a, v in chosen.values}
    known = {f.name for f in dataclasses.fields(RenderSettings)}
    for key, value in chosen.runtime:
        if key not in known:
            raise UsageError(f"{chosen.site}: set {chosen.qualified}: runtime parameter {key!r} is not a "
                             f"render setting")
        fields[key] = value
    return fields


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
    forward: bool = False              # forward pipeline (FORWARD_SHADING); deferred where effects need it
    quality: float = 0.5               # permissible screen-space error 1 / quality px
    sort: str = "sw_corner"            # "off" draws in a seeded random order
    max_tiles: int = 4096
    sun_light_dir: tuple | None = None  # None keeps the UBO default
    conf: dict = field(default_factory=dict)  # further shared_config overrides

    def __post_init__(self):
        if self.ssao_method not in SSAO_METHODS:
            raise UsageError(f"unknown SSAO method {self.ssao_method!r}; valid: {', '.join(SSAO_METHODS)}")
        axes = scene_model().axes
        for axis, (name, encode, _) in AXIS_FIELDS.items():
            value = encode(getattr(self, name))
            if value not in axes[axis].values:
                label = _LABELS.get(name, name.replace("_", " "))
                raise UsageError(f"{label} {getattr(self, name)!r} is not one of {axis}'s values "
                                 f"{list(axes[axis].values)} (shaders/programs.toml)")
        if not 64 <= self.heightmap_size <= 8192:
            raise UsageError(f"heightmap size must be 64..8192, got {self.heightmap_size}")
        if not 1 <= self.shadow_cascades <= 4:
            raise UsageError(f"shadow cascades must be 1..4, got {self.shadow_cascades}")
        if not 16 <= self.shadow_map_size <= 8192:
            raise UsageError(f"shadow map size must be 16..8192, got {self.shadow_map_size}")
        if not (isinstance(self.quality, (int, float)) and math.isfinite(self.quality)
                and 0.0 < self.quality <= 16.0):
            raise UsageError(f"quality must be a number in (0, 16], got {self.quality!r}")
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
        return {axis: encode(getattr(self, name)) for axis, (name, encode, _) in AXIS_FIELDS.items()}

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
