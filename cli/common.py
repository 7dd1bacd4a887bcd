"""What every subcommand module's ``main`` does around its parser: parse, run, report errors."""

from __future__ import annotations

import argparse
import sys

from shaderkit.errors import ShaderkitError


def run_command(name: str, description: str, add_arguments, run, argv=None) -> int:
    """``add_arguments(parser)`` then ``run(args)``; a ShaderkitError prints as
    ``shaderkit NAME: error: ...`` on stderr (no traceback) and gives its exit code."""
    parser = argparse.ArgumentParser(prog=f"shaderkit {name}", description=description)
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except ShaderkitError as err:
        print(f"shaderkit {name}: error: {err}", file=sys.stderr)
        return err.exit_code
