"""The deferred frame (REFERENCE.md section 3), over programs from the ProgramCache.

::

    swap staged programs (frame boundary) -> UBOs (shared, camera, shadow) bound at 0/1/2
    -> select + fetch tiles -> atmosphere into 1 x H -> [shadow cascades] -> geometry pass into
    the G-buffer -> [SSAO + 2 blur passes (+ upsample)] -> compose -> read back

Variants of the effects (REFERENCE.md section 7, report section 4): SSAO kernel or horizon
slices, distance-thinned samples, half resolution (renderer/ssao.py); cascades skipped when
they hold no visible tile (``stats.cascades_drawn``), the 100 km fix, or shadows ray marched
from a heightmap of the tiles (renderer/shadowing.py); the compact G-buffer
(renderer/compact_gbuffer.py: reverse-Z D32F depth instead of the RGBA32F positions).

Forward shading (``RenderSettings.forward``, axis FORWARD_SHADING, the report's comparison):
atmosphere into 1 x H -> compose's sky-only variant into the output -> the tiles front to back,
shaded in the tile stage (terrain_shading.glsl, compose's code) straight into the output with
the G-buffer's depth texture; no G-buffer colour targets, SSAO or shadows (the axis's constraint
keeps the deferred frame where those are on).  Stages: atmosphere, background, geometry.

Only the programs and targets a frame's settings need are made (SSAO and shadows on demand).
Timing: GPU timer queries mean nothing on llvmpipe, so with ``profile=True`` every stage ends
in ``ctx.finish()`` and is timed on the CPU.  Driver work is kept apart: compile + link (in
the cache) and the first draw of each program (llvmpipe generates code there), which runs
once as a 1-pixel scissored warm-up draw before the pass proper.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from shaderkit.renderer.scene.camera import Camera
from shaderkit.renderer.scene.selection import TRIANGLES_PER_TILE, SelectionStats
from shaderkit.renderer.scene.settings import RenderSettings
from shaderkit.resources import bundled_manifest

from .gbuffer import Targets
from .gl_context import RawGL
from .passes_geometry import GroundSamples, TileDrawer, TileTextures, ground_height
from .program_cache import ProgramCache
from .shadowing import HeightmapBuilder, cascades_needed
from .shadows import CASCADE_PLANES, shadow_config
from .ssao import SsaoPasses
from .tile_choice import STAND_IN_WORKERS, TileChoice, same_zoom_neighbours
from .uniforms import SHARED_CONFIG, UniformBuffers

DEFAULT_MANIFEST = str(bundled_manifest())
UNIT = {"texin_albedo": 0, "texin_position": 1, "texin_normal": 2, "texin_atmosphere": 3,
        "texin_ssao": 4, "texin_noise": 5, "texin_depth": 10, "texin_heightmap": 11}
SHADOW_UNIT0 = 6


@contextmanager
def _nothing():
    yield


@dataclass
class FrameStats:
    stages_ms: dict = field(default_factory=dict)  # ours: CPU time per stage (finish()ed if profiled)
    total_ms: float = 0.0
    driver_link_ms: float = 0.0                     # compile + link during this frame
    driver_first_draw_ms: float = 0.0               # first-draw code generation during this frame
    compiles: int = 0
    tiles: int = 0
    triangles: int = 0
    uploads: int = 0
    selection: SelectionStats | None = None
    programs: dict = field(default_factory=dict)    # program -> hash prefix
    cascades_drawn: int = 0                         # shadow cascades rendered this frame
    pending: int = 0                                # streaming: tiles wanted but not loaded yet

    def as_json(self) -> dict:
        out = {k: v for k, v in self.__dict__.items() if k != "selection"}
        out["selection"] = None if self.selection is None else self.selection.summary()
        return out


@dataclass
class Frame:
    image: np.ndarray        # (H, W, 3) uint8, top row first
    stats: FrameStats
    camera: Camera
    settings: RenderSettings
    tiles: tuple = ()
    albedo_kinds: frozenset = frozenset()


class Pipeline(TileChoice):
    def __init__(self, ctx, source, *, manifest=DEFAULT_MANIFEST, cache: ProgramCache | None = None,
                 profile: bool = False, tile_cache: int = 512, fetch_workers: int = 4,
                 streaming: bool = False):
        self.ctx = ctx
        self.source = source
        self.gl = RawGL(ctx)
        self._owns_cache = cache is None
        self.cache = cache or ProgramCache(ctx, manifest)
        self.ubos = UniformBuffers(ctx)
        self.targets = Targets(ctx, self.gl)
        self.textures = TileTextures(ctx, tile_cache, source)  # heights with the neighbours' apron
        self.drawer = TileDrawer(ctx, self.textures)
        self.profile = profile
        self.fetch_workers = fetch_workers
        self.ssao = SsaoPasses(ctx, self.targets, self._screen, UNIT)
        self.heightmap = HeightmapBuilder(ctx)
        self._box_cache: dict = {}
        self._stats: FrameStats | None = None
        self._warm_s = 0.0
        self.last_frame: Frame | None = None
        self.overrides: dict = {}  # program name -> handle used instead (benchmarks: uber shaders)
        self.ground_from_data = True  # the ground beyond the data at the cut's height (False: z = 0)
        self.last_ground_height = 0.0  # world z of that plane in the last frame
        self._ground_samples = GroundSamples()
        self._forward_fbo = None   # (output target, G-buffer, framebuffer) of the forward frame
        # streaming (the viewer): tiles load on worker threads, a frame draws what has arrived
        self.loader = None
        if streaming:
            from shaderkit.renderer.terrain.streaming import TileLoader

            self.loader = TileLoader(source, workers=fetch_workers + STAND_IN_WORKERS,
                                     capacity=max(2 * tile_cache, 64),
                                     neighbours=self.textures.source is not None and self.textures.apron)

    # -- programs ------------------------------------------------------------------------------
    def is_forward(self, settings: RenderSettings) -> bool:
        """Whether this frame draws the forward path (FORWARD_SHADING 1 after the constraints)."""
        return self.cache.manifest.scenes.normalize(settings.axis_values()).get("FORWARD_SHADING", 0) == 1

    def programs_for(self, settings: RenderSettings) -> dict:
        """Handles for the programs this frame runs (compiled on first use only)."""
        # an axis whose constraint fails is at its default: the same program, one cache entry
        values = self.cache.manifest.scenes.normalize(settings.axis_values())

        def get(name, **extra):
            if name in self.overrides:
                return self.overrides[name]
            spec = self.cache.manifest.programs[name]
            v = {a.name: values[a.name] for a in spec.axes if a.name in values}
            v.update(extra)
            return self.cache.get(name, v)

        handles = {"atmosphere_bg": get("atmosphere_bg"), "tile": get("tile"), "compose": get("compose")}
        if settings.ssao:
            handles["ssao"] = get("ssao")
            handles["ssao_blur_0"] = get("ssao_blur", SSAO_BLUR_DIRECTION=0)
            handles["ssao_blur_1"] = get("ssao_blur", SSAO_BLUR_DIRECTION=1)
            if settings.ssao_half_res:
                handles["ssao_upsample"] = get("ssao_upsample")
        if settings.csm and not settings.raymarch_shadows:
            handles["shadowmap"] = get("shadowmap")
        return handles

    # -- timing --------------------------------------------------------------------------------
    @contextmanager
    def _stage(self, name: str):
        warm_before = self._warm_s
        start = time.perf_counter()
        yield
        if self.profile:
            self.ctx.finish()
        spent = time.perf_counter() - start - (self._warm_s - warm_before)
        self._stats.stages_ms[name] = self._stats.stages_ms.get(name, 0.0) + spent * 1e3

    def _warm(self, handle, fbo, draw) -> None:
        """First draw of a program: 1 pixel, timed as driver work (pass output is redrawn)."""
        if not handle.needs_warmup:
            return
        fbo.use()
        self.ctx.finish()
        start = time.perf_counter()
        self.ctx.scissor = (0, 0, 1, 1)
        draw()
        self.ctx.finish()
        self.ctx.scissor = None
        seconds = time.perf_counter() - start
        handle.record_first_draw(seconds)
        self._warm_s += seconds

    def _screen(self, handle, fbo, textures: dict, **uniforms) -> None:
        import moderngl

        def draw():
            for unit, texture in textures.items():
                texture.use(unit)
            handle.set(**uniforms)
            handle.vertex_array(None).render(moderngl.TRIANGLES, vertices=3)

        self.ctx.disable(moderngl.DEPTH_TEST)  # the screen triangle sits at z = 1
        self._warm(handle, fbo, draw)
        fbo.use()
        draw()

    # -- the frame -----------------------------------------------------------------------------
    def render(self, camera: Camera, settings: RenderSettings | None = None, *, wait: bool = False) -> Frame:
        """One frame.  A streaming pipeline draws the tiles loaded so far (``stats.pending``: how
        many it lacks) unless ``wait``; otherwise every tile is fetched first (the default)."""
        settings = settings or RenderSettings()
        stream = self.loader is not None and not wait
        stats = self._stats = FrameStats()
        before = self.cache.stats.as_json()
        self._warm_s = 0.0
        start = time.perf_counter()
        self.cache.swap()
        self.targets.ensure(camera.viewport, settings.compact_gbuffer)
        t = self.targets
        handles = self.programs_for(settings)
        stats.programs = {k: h.program_hash[:12] for k, h in handles.items()}

        with self._stage("uniforms"):
            shared = self.ubos.update("shared_config", settings.shared_config())
            if settings.compact_gbuffer:
                from .compact_gbuffer import reverse_z_camera_config
                self.ubos.update("camera_config", reverse_z_camera_config(camera))
            else:
                self.ubos.update("camera_config", camera.camera_config())
            if "shadowmap" in handles:
                light = SHARED_CONFIG.unpack(shared)["sun_light_dir"]
                self.ubos.update("shadow_config", shadow_config(
                    camera, light, settings.shadow_cascades, settings.shadow_map_size))
            self.ubos.bind()
        with self._stage("select"):
            if stream:
                selection, tiles, known, stats.pending = self.select_streaming(camera, settings)
            else:
                selection, tiles = self.select(camera, settings)
        uploads = self.textures.uploads
        with self._stage("upload"):
            if not stream:
                self.full_textures(tiles)   # a streamed stand-in's apron-less texture is not kept
                known = self.textures.prefetch_neighbours(tiles, self.fetch_workers)
            kinds = frozenset(self.textures.get(data, known)[2] for data in tiles)
            if self.loader is not None and not stream:  # what the waiting frame fetched: loaded
                for data in tiles:
                    self.loader.put(data, {n: known[n] for n in same_zoom_neighbours(data.tile) if n in known})
        stats.uploads = self.textures.uploads - uploads
        stats.selection = selection.stats
        stats.tiles = len(tiles)
        stats.triangles = TRIANGLES_PER_TILE * len(tiles)

        with self._stage("atmosphere"):
            ground = ground_height(tiles, camera.position[2], self._ground_samples) if self.ground_from_data else 0.0
            self.last_ground_height = ground
            self._screen(handles["atmosphere_bg"], t.sky.fbo, {}, ground_height=ground)
        shadow_textures, shadow_uniforms = {}, {}
        if "shadowmap" in handles:
            with self._stage("shadows"):
                maps = t.ensure_shadows(settings.shadow_map_size, settings.shadow_cascades)
                needed = (cascades_needed(camera, tiles, CASCADE_PLANES, settings.shadow_cascades, self._box_cache)
                          if settings.csm_skip_empty else [True] * settings.shadow_cascades)
                self._shadows(handles["shadowmap"], maps, tiles, camera, needed)
                stats.cascades_drawn = sum(needed)
                shadow_textures = {SHADOW_UNIT0 + i: tex for i, tex in enumerate(maps.textures)}
        elif settings.raymarch_shadows and tiles:
            with self._stage("shadows"):  # the heightmap: CPU resampling + upload, cached per view
                shadow_textures = {UNIT["texin_heightmap"]: self.heightmap.update(
                    tiles, camera.position, settings.heightmap_size)}
                shadow_uniforms = self.heightmap.uniforms()
        if self.is_forward(settings):
            return self._finish_forward(handles, tiles, camera, settings, kinds, start, before)
        with self._stage("geometry"):
            self._geometry(handles["tile"], tiles, camera)
        g = t.gbuffer
        ssao_texture = None
        if settings.ssao:
            with self._stage("ssao"):
                ssao_texture = self.ssao.run(handles, settings)
        with self._stage("compose"):
            textures = {UNIT["texin_albedo"]: g["albedo"], UNIT["texin_normal"]: g["normal"],
                        UNIT["texin_atmosphere"]: t.sky.texture, **self.ssao.gbuffer_inputs()[0]}
            if ssao_texture is not None:
                textures[UNIT["texin_ssao"]] = ssao_texture
            textures.update(shadow_textures)
            samplers = {name: unit for name, unit in UNIT.items()}
            samplers.update({f"shadow_map_{i}": SHADOW_UNIT0 + i for i in range(4)})
            samplers.update(settings.height_line_uniforms())
            samplers["shadow_readout"] = int(settings.shadow_readout)  # compose's shadow-term debug output
            self._screen(handles["compose"], t.output.fbo, textures, **samplers, **shadow_uniforms)
        return self._finish(kinds, start, before, camera, settings, tiles)

    def _finish(self, kinds, start, before, camera, settings, tiles) -> Frame:
        import moderngl

        ctx, stats = self.ctx, self._stats
        with self._stage("readback"):
            image = self.targets.output.read_rgb()
        stats.total_ms = (time.perf_counter() - start) * 1e3
        after = self.cache.stats.as_json()
        stats.driver_link_ms = (after["link_seconds"] - before["link_seconds"]) * 1e3
        stats.driver_first_draw_ms = (after["first_draw_seconds"] - before["first_draw_seconds"]) * 1e3
        stats.compiles = after["compiles"] - before["compiles"]
        ctx.disable(moderngl.DEPTH_TEST)
        frame = Frame(image, stats, camera, settings, tuple(d.tile for d in tiles), kinds)
        self.last_frame = frame
        return frame

    def forward_framebuffer(self):
        """The output colour target with the G-buffer's D32F depth (the forward frame draws here)."""
        t = self.targets
        cached = self._forward_fbo
        if cached is None or cached[0] is not t.output or cached[1] is not t.gbuffer:
            if cached is not None:
                cached[2].release()
            self._forward_fbo = (t.output, t.gbuffer,
                                 self.ctx.framebuffer([t.output.texture], t.gbuffer["depth"]))
        return self._forward_fbo[2]

    def _finish_forward(self, handles, tiles, camera, settings, kinds, start, before) -> Frame:
        """The forward frame after the sky buffer: background, then shaded tiles, read back."""
        import moderngl

        t = self.targets
        fbo = self.forward_framebuffer()
        sky_unit = UNIT["texin_atmosphere"]
        tile = handles["tile"]
        with self._stage("background"):
            t.sky.texture.use(sky_unit)
            tile.set(texin_atmosphere=sky_unit)
            self.ctx.enable(moderngl.DEPTH_TEST)
            self.ctx.depth_func = "<"
            if tiles:  # the 1-pixel warm-up draw (driver work), cleared with the rest below
                self._warm(tile, fbo, lambda: self.drawer.draw(tile, tiles, camera.position, limit=1))
            fbo.use()
            fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
            self._screen(handles["compose"], fbo, {sky_unit: t.sky.texture}, texin_atmosphere=sky_unit)
        with self._stage("geometry"):  # front to back, shaded as drawn
            self.ctx.enable(moderngl.DEPTH_TEST)
            fbo.use()
            self.drawer.draw(tile, tiles, camera.position)
        return self._finish(kinds, start, before, camera, settings, tiles)

    def _geometry(self, handle, tiles, camera) -> None:
        import moderngl

        g = self.targets.gbuffer
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.depth_func = ">" if g.compact else "<"  # reverse-Z: nearer is larger
        clip = g.depth_gl.zero_to_one() if g.compact else _nothing()
        with clip:
            if tiles:
                self._warm(handle, g.fbo, lambda: (g.use(), self.drawer.draw(handle, tiles, camera.position, limit=1)))
            g.clear()
            g.use()
            self.drawer.draw(handle, tiles, camera.position)
        self.ctx.depth_func = "<"

    def _shadows(self, handle, maps, tiles, camera, needed) -> None:
        import moderngl

        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.depth_func = "<"
        for layer, fbo in enumerate(maps.fbos):
            if not needed[layer]:  # no visible tile in this slice: no pixel looks it up
                continue
            handle.set(current_layer=layer)
            if tiles:
                self._warm(handle, fbo, lambda: self.drawer.draw(handle, tiles, camera.position, limit=1))
            fbo.use()
            fbo.clear(depth=1.0)
            self.drawer.draw(handle, tiles, camera.position)

    # -- read-back -----------------------------------------------------------------------------
    def pick(self, x: int, y: int):
        """The world point under pixel (x, y) (top-left origin) of the last frame."""
        from shaderkit.renderer.scene.picking import pick

        frame = self.last_frame
        if frame is None:
            from shaderkit.renderer.errors import UsageError
            raise UsageError("nothing rendered yet: render a frame before picking")
        from shaderkit.renderer.scene.picking import FLOAT32_BITS, ORIGINAL_LOG

        if frame.settings.forward and self.is_forward(frame.settings):
            from shaderkit.renderer.errors import UsageError
            raise UsageError("picking reads the G-buffer: render a deferred frame (forward off) to pick")
        code = self.targets.gbuffer.read_distance_code(x, y)
        codec = FLOAT32_BITS if frame.settings.distance_encoding == 1 else ORIGINAL_LOG
        return pick(frame.camera, frame.camera.pixel_to_ndc(x + 0.5, y + 0.5), code, codec)

    def release(self) -> None:
        if self.loader is not None:
            self.loader.close()
        if self._forward_fbo is not None:
            self._forward_fbo[2].release()
            self._forward_fbo = None
        self.targets.release()
        self.textures.release()
        self.drawer.release()
        self.ubos.release()
        self.ssao.release()
        self.heightmap.release()
        if self._owns_cache:
            self.cache.release()

