"""``shaderkit lsp``: the GLSL language server over stdio (default) or TCP on 127.0.0.1."""

from __future__ import annotations

import argparse
import logging
import os
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="shaderkit lsp", description=__doc__)
    p.add_argument("--stdio", action="store_true", help="talk LSP over stdin/stdout (the default)")
    p.add_argument("--tcp", type=int, metavar="PORT", default=None, help="listen on 127.0.0.1:PORT instead")
    p.add_argument("--root", default=None,
                   help="shader folder with programs.toml (default: the nearest folder upwards of each file)")
    p.add_argument("--debounce-ms", type=int, default=150, help="wait this long after a keystroke (150)")
    p.add_argument("--max-programs", type=int, default=64,
                   help="distinct programs compiled per edit at most (64); a log message says when capped")
    p.add_argument("--server", default=None, metavar="URL",
                   help="also show the diagnostics browsers and phones posted to this running `serve` "
                        "(polled every --poll-s seconds; paths relative to --root or ./shaders)")
    p.add_argument("--poll-s", type=float, default=2.0, help="--server polling interval (2)")
    p.add_argument("--log-level", default="WARNING", help="logging on stderr (WARNING)")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr)
    from shaderkit.lsp.server import create_server

    root = os.path.abspath(args.root) if args.root else None
    server = create_server(root, debounce=args.debounce_ms / 1000, cap=args.max_programs,
                           server_url=args.server, poll=args.poll_s)
    if args.tcp is not None:
        server.start_tcp("127.0.0.1", args.tcp)
        return 0
    # the protocol owns the real stdout; anything a driver prints goes to stderr instead
    out = os.fdopen(os.dup(sys.stdout.fileno()), "wb", buffering=0)
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    server.start_io(sys.stdin.buffer, out)
    return 0
