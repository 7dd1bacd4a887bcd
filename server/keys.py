"""Every typed ``web.AppKey`` of the server application, in one place."""

from __future__ import annotations

import jinja2
from aiohttp import web

from .clients import ConnectionRegistry
from .config import ServerConfig
from .reload import Reloader
from .reports import DiagnosticsBoard
from .revisions import RevisionStore
from .tiles import TileService

config = web.AppKey("config", ServerConfig)
store = web.AppKey("store", RevisionStore)
reloader = web.AppKey("reloader", Reloader)
connections = web.AppKey("connections", ConnectionRegistry)
diagnostics = web.AppKey("diagnostics", DiagnosticsBoard)
templates = web.AppKey("templates", jinja2.Environment)
# {"n": reports being mapped, "executor": the one report thread} (POST /diagnostics)
report_jobs = web.AppKey("report_jobs", dict)
# terrain tiles (serve --dem / --tiles); absent when no tile source is configured
tiles = web.AppKey("tiles", TileService)
