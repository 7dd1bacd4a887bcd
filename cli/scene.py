"""``cli.py sun LAT LON TIME`` and ``cli.py url decode|encode``: options in, plain functions of
``renderer.scene.sun`` / ``renderer.scene.urlstate`` called, their results printed."""

from __future__ import annotations

import argparse
import json
import sys

from shaderkit.errors import UsageError

from .common import run_command

# --- sun ----------------------------------------------------------------------------------------

def add_sun_arguments(parser: argparse.ArgumentParser) -> None:
    from shaderkit.renderer.scene.sun import ALGORITHMS, DEFAULT_ALGORITHM

    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter

    parser.add_argument("lat", type=float, help="latitude, degrees north")
    parser.add_argument("lon", type=float, help="longitude, degrees east")
    parser.add_argument("time", help="ISO 8601 time; with an offset (...Z, ...+01:00) or with --tz")
    parser.add_argument("--tz", default=None, help="zone of a TIME without offset: "
                        "IANA name (Europe/Vienna), UTC or +HH:MM")
    parser.add_argument("--algorithm", choices=ALGORITHMS, default=DEFAULT_ALGORITHM,
                        help="spa: NREL SPA (~1e-5 deg); suncalc: the original's port (its test vector)")
    parser.add_argument("--altitude", type=float, default=0.0, help="observer metres (spa parallax)")
    parser.add_argument("--pressure", type=float, default=1013.25, help="hPa, for refraction")
    parser.add_argument("--temperature", type=float, default=12.0, help="deg C, for refraction")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run_sun(args) -> int:
    from shaderkit.renderer.scene.sun import parse_time, sun_report

    res = sun_report(parse_time(args.time, args.tz), args.lat, args.lon, algorithm=args.algorithm,
                     altitude=args.altitude, pressure_hpa=args.pressure, temperature_c=args.temperature)
    if args.json:
        print(json.dumps(res))
        return 0
    vec = ", ".join(f"{v:.6f}" for v in res["light_dir"])
    print(f"time       {res['utc']} ({res['local']})\nalgorithm  {res['algorithm']}\n"
          f"azimuth    {res['azimuth_deg']:.4f} deg (clockwise from north)\n"
          f"zenith     {res['zenith_deg']:.4f} deg geometric, "
          f"{res['apparent_zenith_deg']:.4f} apparent\n"
          f"elevation  {res['elevation_deg']:.4f} deg geometric, "
          f"{res['apparent_elevation_deg']:.4f} apparent (refraction {res['refraction_deg']:.4f})\n"
          f"light_dir  ({vec}) from the geometric zenith, as the original")
    return 0


def sun_main(argv=None) -> int:
    return run_command("sun", "sun angles and light direction", add_sun_arguments, run_sun, argv)


# --- url ----------------------------------------------------------------------------------------

def add_url_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="url_command", required=True)
    p = sub.add_parser("decode", help="print the scene state of a URL or query string")
    p.add_argument("query", help="URL, ?query or query (quote it: it contains '&')")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p = sub.add_parser("encode", help="print the query string of a scene state")
    p.add_argument("--from-json", metavar="FILE", default=None,
                   help="state as `url decode --json` prints it ('-': stdin); default: the "
                        "original's default config only")


def _read_json(path: str):
    try:
        if path == "-":
            return json.load(sys.stdin)
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, ValueError) as err:
        raise UsageError(f"cannot read {path}: {err}") from None


def run_url(args) -> int:
    from shaderkit.renderer.scene.urlstate import UrlState, decode_query, default_config, encode_query

    if args.url_command == "decode":
        state = decode_query(args.query)
        if args.json:
            print(json.dumps(state.to_json()))
            return 0
        for key, value in state.to_json().items():
            if isinstance(value, dict) and key == "config":
                print("config:")
                for name, v in value.items():
                    print(f"  {name:<28} {v}")
            else:
                print(f"{key + ':':<8} {'(absent)' if value is None else value}")
        return 0
    if args.from_json is None:
        state = UrlState(config=default_config())
    else:
        state = UrlState.from_json(_read_json(args.from_json))
    print(encode_query(state))
    return 0


def url_main(argv=None) -> int:
    return run_command("url", "scene state in the URL", add_url_arguments, run_url, argv)
