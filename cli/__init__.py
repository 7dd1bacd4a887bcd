#!/usr/bin/env python3
"""shaderkit command line: argparse in front of the packages, no logic of its own.

Exit codes: 0 ok, 1 shader errors, 2 usage or I/O errors.  Errors print on stderr as
``path:line:col: error: ...`` without a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

STAGE_SUFFIXES = (".vert", ".frag", ".geom", ".comp")


def _add_source_options(p: argparse.ArgumentParser, target_choices=("gl330", "es300")) -> None:
    p.add_argument("-I", dest="include_dirs", action="append", default=[], metavar="DIR",
                   help="include root (searched in order, before the top-level file's folder)")
    p.add_argument("-D", dest="defines", action="append", default=[], metavar="NAME[=VALUE]",
                   help="define injected right after #version")
    p.add_argument("--target", choices=target_choices, default=None,
                   help="GLSL target; adds #version when the file has none")


def cmd_preprocess(args) -> int:
    from shaderkit import preprocess
    from shaderkit.preprocess import parse_define_args

    unit = preprocess(args.file, include_dirs=args.include_dirs,
                      defines=parse_define_args(args.defines), target=args.target)
    if args.origin_map:  # written first: a bad path must fail before any output
        try:
            with open(args.origin_map, "w", encoding="utf-8") as fh:
                json.dump(unit.to_origin_json(), fh, indent=1)
                fh.write("\n")
        except OSError as err:
            print(f"shaderkit: cannot write {args.origin_map}: {err.strerror}", file=sys.stderr)
            return 2
    sys.stdout.write(unit.text)
    return 0


def _variant_selection(value: str):
    from shaderkit.build import parse_selection

    return parse_selection(value)


VARIANTS_HELP = ("used: what the manifest's variant sets and toggles reach; all: the full matrix "
                 "(constraints applied); defaults: one per program; SET[,SET]: those sets' reach; "
                 "FILE: a JSON list of {program, defines}")
ROOT_HELP = "shader folder with programs.toml (default: ./shaders if it has one, else the shipped shaders)"


def _root(args) -> str:
    from shaderkit.resources import default_shader_root

    return args.root if args.root is not None else str(default_shader_root())


def _manifest_path(root: str) -> str:
    return os.path.join(root, "programs.toml")


def cmd_check(args) -> int:
    from shaderkit.check import check_files, check_variants, find_stage_files
    from shaderkit.diagnostics import format_diagnostics
    from shaderkit.preprocess import parse_define_args

    if args.variants:
        if args.files or args.defines:
            print("shaderkit: --variants checks the manifest's programs; give no FILE or -D",
                  file=sys.stderr)
            return 2
        targets = None if args.target in (None, "all") else [args.target]
        cache_dir = args.cache_dir or os.environ.get("SHADERKIT_CACHE_DIR") or None
        report = check_variants(_manifest_path(_root(args)), _variant_selection(args.variants),
                                targets=targets, jobs=args.jobs, scheduler=args.scheduler,
                                cache_dir=cache_dir, use_cache=not args.no_cache)
    else:
        if args.scheduler or args.cache_dir or args.no_cache:
            print("shaderkit: --scheduler, --cache-dir and --no-cache apply to --variants checks",
                  file=sys.stderr)
            return 2
        files = args.files or find_stage_files(_root(args))
        if not files:
            print(f"shaderkit: no stage files ({', '.join(STAGE_SUFFIXES)}) under {_root(args)}",
                  file=sys.stderr)
            return 2
        report = check_files(files, include_dirs=args.include_dirs,
                             defines=parse_define_args(args.defines), target=args.target)
    out = format_diagnostics(report.diagnostics, args.format)
    if out:
        (sys.stdout if args.format != "text" else sys.stderr).write(out)
    if args.format == "text":
        print(report.summary(), file=sys.stderr)
    return 1 if report.errors else 0


def cmd_variants(args) -> int:
    from shaderkit.matrix import Matrix, analyse_matrix, matrix_size
    from shaderkit.programs import load_manifest
    from shaderkit.progress import Progress
    from shaderkit.variants import VariantResolver

    manifest = load_manifest(_manifest_path(_root(args)))
    for warning in manifest.scenes.warnings:
        print(warning, file=sys.stderr)
    names = [args.program] if args.program else sorted(manifest.programs)
    for name in names:
        if name not in manifest.programs:
            print(f"shaderkit: unknown program {name} (known: {', '.join(sorted(manifest.programs))})",
                  file=sys.stderr)
            return 2
    resolver = VariantResolver(manifest)
    matrix = Matrix(resolver)
    total = sum(matrix_size(resolver, manifest.programs[n], manifest.targets) for n in names)
    with Progress(total, "variants", "key") as bar:
        reports = {n: analyse_matrix(matrix, manifest.programs[n], tick=bar.update).as_json() for n in names}
        bar.summary = (f"variants: {len(names)} program(s), {bar.done} key(s) x target evaluated "
                       f"in {bar.seconds:.1f} s")
    if args.json:
        print(json.dumps({"programs": reports}, indent=1, sort_keys=True))
        return 0
    print(f"{'program':<16}{'requested':>10}{'unique':>8}{'texts':>7}{'reachable':>10}{'r.unique':>9}"
          f"  effective axes / dead axes")
    for n, r in reports.items():
        print(f"{n:<16}{r['requested']:>10}{r['unique']:>8}{r['unique_texts']:>7}{r['reachable']:>10}"
              f"{r['reachable_unique']:>9}  {', '.join(r['effective']) or '-'} / {', '.join(r['dead']) or '-'}")
    return 0


def cmd_build(args) -> int:
    from shaderkit.build import build_bundle

    counts = build_bundle(_manifest_path(_root(args)), _variant_selection(args.variants),
                          targets=None if args.target in (None, "all") else [args.target], out_dir=args.out,
                          format=args.format)
    for warning in counts.get("warnings", ()):
        print(warning, file=sys.stderr)
    return 0


def cmd_remap(args) -> int:
    from shaderkit import preprocess
    from shaderkit.diagnostics import format_diagnostics, parse_log, remap
    from shaderkit.preprocess import parse_define_args

    unit = preprocess(args.file, include_dirs=args.include_dirs,
                      defines=parse_define_args(args.defines), target=args.target)
    if args.log in (None, "-"):
        log = sys.stdin.read()
    else:
        try:
            with open(args.log, encoding="utf-8", errors="replace") as fh:
                log = fh.read()
        except OSError as err:
            print(f"shaderkit: cannot read {args.log}: {err.strerror}", file=sys.stderr)
            return 2
    diags = remap(parse_log(log, vendor=args.vendor), unit)
    sys.stdout.write(format_diagnostics(diags, args.format))
    return 1 if any(d.severity == "error" for d in diags) else 0


def _served_variants(value: str):
    which = _variant_selection(value)
    return tuple(which) if isinstance(which, list) else which


def cmd_serve(args) -> int:
    from shaderkit.server import ServerConfig, run
    from shaderkit.server.config import DEFAULT_ORIGINS

    return run(ServerConfig(root=_root(args), host=args.host, port=args.port,
                            debounce_ms=args.debounce_ms, variants=_served_variants(args.variants),
                            format=args.format,
                            allowed_origins=DEFAULT_ORIGINS + tuple(args.allow_origin),
                            allowed_hosts=tuple(args.allow_host),
                            max_connections=args.max_connections,
                            dem=args.dem, tiles=args.tiles, ortho=args.ortho,
                            tile_cache_dir=args.tile_cache))


# command -> (module in cli/, its main, help); imported on use, so the others start without numpy
DELEGATED = {
    "render": ("render", "main",
               "render terrain to a PNG (embedded DEM by default; --preset, --dem, --tiles)"),
    "profile": ("render", "profile_main",
                "frame profiler: per-stage timers over N frames, table and PNG chart"),
    "sun": ("scene", "sun_main", "sun position and light direction at a place and time (LAT LON TIME)"),
    "url": ("scene", "url_main", "decode or encode the web build's URL scene state"),
    "tiles": ("tiles", "main", "write a DEM's {z}/{x}/{y}.png height-tile pyramid (parallel, resumable)"),
    "view": ("view", "main", "the desktop viewer: a window running render's pipeline (orbit, presets, "
                             "hot reload, panel)"),
    "lsp": ("lsp", "main", "GLSL language server (stdio or --tcp PORT): mapped diagnostics from the real "
                           "compilers, include and macro navigation"),
}


def cmd_bench(args) -> int:
    from benchmarks import run_benchmark

    return run_benchmark(args.name, args.rest)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shaderkit", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("preprocess", help="print the flattened source of FILE")
    p.add_argument("file")
    _add_source_options(p)
    p.add_argument("--origin-map", metavar="OUT.json", help="write the origin map as JSON")
    p.set_defaults(func=cmd_preprocess)

    p = sub.add_parser("check", help="compile stage files with the real compilers")
    p.add_argument("files", nargs="*", metavar="FILE")
    _add_source_options(p, ("gl330", "es300", "all"))
    p.add_argument("--root", default=None, help=ROOT_HELP + "; where to look when no FILE is given")
    p.add_argument("--format", choices=("text", "json", "github"), default="text")
    p.add_argument("--variants", metavar="used|all|defaults|SET[,SET]|FILE",
                   help="check the manifest's variants (ROOT/programs.toml) instead of files: " + VARIANTS_HELP)
    p.add_argument("--jobs", type=int, default=None,
                   help="local Dask worker processes for --variants (default: CPU count)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help="compile --variants on this running Dask cluster instead of local workers")
    p.add_argument("--cache-dir", metavar="DIR", default=None,
                   help="results cache (default: $SHADERKIT_CACHE_DIR, else $XDG_CACHE_HOME/shaderkit/check)")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the results cache")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("variants", help="variant counts (full matrix and reachable), effective and dead "
                                        "axes per program")
    p.add_argument("--root", default=None, help=ROOT_HELP)
    p.add_argument("--program", default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_variants)

    p = sub.add_parser("build", help="write a reproducible bundle of the manifest's variants "
                                     "(residual texts + a variant table; --format texts: every variant's texts)")
    p.add_argument("--root", default=None, help=ROOT_HELP)
    p.add_argument("--out", default="dist")
    p.add_argument("--target", choices=("gl330", "es300", "all"), default=None)
    p.add_argument("--variants", default="used", metavar="used|all|defaults|SET[,SET]|FILE",
                   help=VARIANTS_HELP + " (default: used)")
    p.add_argument("--format", choices=("matrix", "texts"), default="matrix",
                   help="matrix (default): one residual text per stage and target and a table of the "
                        "variants, a client sets the define lines; texts: every variant's flattened texts")
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("remap", help="map a driver log for FILE's flattened source back to the sources")
    p.add_argument("file")
    _add_source_options(p)
    p.add_argument("--log", help="log file (default: standard input)")
    p.add_argument("--vendor", default=None, help="log format (default: detect per line)")
    p.add_argument("--format", choices=("text", "json", "github"), default="text")
    p.set_defaults(func=cmd_remap)

    p = sub.add_parser("serve", help="hot-reload server: watch ROOT, serve revisions over HTTP")
    p.add_argument("--root", default=None, help=ROOT_HELP)
    p.add_argument("--host", default="127.0.0.1", help="bind address (default: loopback only)")
    p.add_argument("--port", type=int, default=5500)
    p.add_argument("--debounce-ms", type=int, default=30, metavar="N",
                   help="quiet time after the last file event before a rebuild")
    p.add_argument("--variants", default="used",
                   metavar="used|all|defaults|SET[,SET]|FILE",
                   help="which variants each revision resolves: " + VARIANTS_HELP + " (default: used)")
    p.add_argument("--format", choices=("matrix", "texts"), default="matrix",
                   help="matrix (default): one residual text per stage and a variant table, clients set "
                        "the define lines (republishes in tens of ms); texts: every variant's flattened "
                        "texts, as cli.py build writes them")
    p.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                   help="another web origin that may read (CORS) and post diagnostics, e.g. "
                        "https://app.example or http://devbox:* (repeatable; loopback ones always may)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="another Host name served while bound to loopback (repeatable; "
                        "others get 421, against DNS rebinding)")
    p.add_argument("--max-connections", type=int, default=1024, metavar="N",
                   help="open connections at most; beyond, 503 (default 1024, and below the "
                        "descriptor limit)")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--dem", default=None, metavar="FILE",
                        help="also serve GET /tiles/{z}/{x}/{y}.png (TMS), made from this DEM on demand "
                             "(GeoTIFF, COG, .npz)")
    source.add_argument("--tiles", default=None, metavar="DIR",
                        help="also serve the {z}/{x}/{y}.png height tiles of this folder as they are "
                             "(its {z}/{x}/{y}.jpeg files as GET /ortho/...)")
    p.add_argument("--ortho", default=None, metavar="DIR",
                   help="serve GET /ortho/{z}/{x}/{y}.jpeg from this folder's {z}/{x}/{y}.jpeg files")
    p.add_argument("--tile-cache", default=None, metavar="DIR",
                   help="with --dem: keep the tiles made on disk too (default: in memory only)")
    p.set_defaults(func=cmd_serve)

    # numpy-backed commands parse their own options (see main)
    for name, (_, _, text) in DELEGATED.items():
        sub.add_parser(name, help=text, add_help=False)

    p = sub.add_parser("bench", help="run a benchmark (preprocess, variants, sun, ...)")
    p.add_argument("name")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="benchmark options (--json, ...)")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv=None) -> int:
    from shaderkit.errors import ShaderkitError

    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if argv and argv[0] in DELEGATED:
            import importlib
            module, func, _ = DELEGATED[argv[0]]
            return getattr(importlib.import_module(f"shaderkit.cli.{module}"), func)(argv[1:])
        args = build_parser().parse_args(argv)
        return args.func(args)
    except ShaderkitError as err:
        print(str(err), file=sys.stderr)
        return err.exit_code
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
