"""The SSAO passes of a frame: the SSAO program, the two blur directions and, for the half-
resolution variant, the depth-aware upsampler (shaders/ssao*.frag).

    full:  ssao -> blur 0 -> blur 1                                (full-size R8 ping-pong)
    half:  ssao -> blur 0 -> blur 1 (half-size R8) -> upsample     (into the full-size target)
"""

from __future__ import annotations

from .shadows import ssao_kernel, ssao_noise


class SsaoPasses:
    def __init__(self, ctx, targets, screen, units: dict):
        self.ctx, self.targets, self.screen, self.units = ctx, targets, screen, units
        self._noise = None

    def noise(self):
        if self._noise is None:
            import moderngl

            self._noise = self.ctx.texture((4, 4), 3, ssao_noise().tobytes(), dtype="f4")
            self._noise.filter = (moderngl.NEAREST, moderngl.NEAREST)
        return self._noise

    def gbuffer_inputs(self) -> tuple[dict, dict]:
        """(unit -> texture, sampler -> unit) for the position source of this G-buffer."""
        g, u = self.targets.gbuffer, self.units
        if g.compact:
            return {u["texin_depth"]: g["depth"]}, {"texin_depth": u["texin_depth"]}
        return {u["texin_position"]: g["position"]}, {"texin_position": u["texin_position"]}

    def run(self, handles, settings):
        """Draws the passes; returns the full-size AO texture for compose."""
        g, u = self.targets.gbuffer, self.units
        full = self.targets.ensure_ssao()
        first, second = self.targets.ensure_ssao_low() if settings.ssao_half_res else full
        ssao = handles["ssao"]
        samples = ssao.program.get("samples", None)
        if samples is not None:
            samples.write(ssao_kernel(settings.ssao_kernel).tobytes())
        textures, samplers = self.gbuffer_inputs()
        self.screen(ssao, first.fbo, {**textures, u["texin_normal"]: g["normal"], u["texin_noise"]: self.noise()},
                    **samplers, texin_normal=u["texin_normal"], texin_noise=u["texin_noise"])
        # SSAO_BLUR_SKY 1 reads the G-buffer's positions (unused, hence dropped, otherwise)
        blur_in, blur_samplers = (textures, samplers) if settings.ssao_blur_sky else ({}, {})
        self.screen(handles["ssao_blur_0"], second.fbo, {**blur_in, u["texin_ssao"]: first.texture},
                    **blur_samplers, texin_ssao=u["texin_ssao"])
        self.screen(handles["ssao_blur_1"], first.fbo, {**blur_in, u["texin_ssao"]: second.texture},
                    **blur_samplers, texin_ssao=u["texin_ssao"])
        if not settings.ssao_half_res:
            return first.texture
        self.screen(handles["ssao_upsample"], full[0].fbo, {**textures, u["texin_ssao"]: first.texture},
                    **samplers, texin_ssao=u["texin_ssao"])
        return full[0].texture

    def release(self) -> None:
        if self._noise is not None:
            self._noise.release()
            self._noise = None
