"""The project's GLSL sources and their manifest (programs.toml): data only, shipped as ``shaderkit.shaders``."""
