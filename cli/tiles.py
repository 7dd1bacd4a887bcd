"""``cli.py tiles --dem FILE --out DIR``: a DEM -> the original's {z}/{x}/{y}.png height-tile pyramid
(renderer/terrain/pyramid.py): parallel, resumable, with metadata.json; servable as static files."""

from __future__ import annotations

import argparse
import json
import sys

from .common import run_command

TILES_DOC = ("write a DEM's 65 x 65 height tiles {z}/{x}/{y}.png (TMS, the original's encoding), in "
             "parallel, resumable (a rerun writes only missing tiles), with metadata.json")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter
    parser.add_argument("--dem", metavar="FILE", required=True,
                        help="GeoTIFF / COG / any raster GDAL reads (any CRS), or an NPZ with a 'crs' key")
    parser.add_argument("--out", metavar="DIR", required=True, help="tile folder (created)")
    parser.add_argument("--zoom", metavar="MIN-MAX", default=None,
                        help="zoom range; default: 0 to the DEM's native zoom + 2 (what render --dem uses)")
    parser.add_argument("--bounds", metavar="W,S,E,N", default=None,
                        help="lon/lat degrees; default: the DEM's bounds")
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="worker processes; default: the CPU count")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")


def run_tiles(args) -> int:
    from shaderkit.renderer.terrain.pyramid import build_pyramid, parse_bounds, parse_zoom_range, summary_json

    zooms = parse_zoom_range(args.zoom) if args.zoom else None
    bounds = parse_bounds(args.bounds) if args.bounds else None
    summary = build_pyramid(args.dem, args.out, zooms=zooms, bounds=bounds, jobs=args.jobs,
                            log=lambda line: print(line, file=sys.stderr))
    if args.json:
        print(json.dumps(summary_json(summary)))
    return 0


def main(argv=None) -> int:
    """``cli.py tiles --dem FILE --out DIR [--zoom MIN-MAX] [--bounds W,S,E,N] [--jobs N]``."""
    return run_command("tiles", TILES_DOC, add_arguments, run_tiles, argv)
