#!/usr/bin/env python3
"""``python cli.py COMMAND``: the shaderkit command line from a checkout (installed: ``shaderkit COMMAND``).

The parsers live in the ``cli/`` folder, installed as ``shaderkit.cli``.
"""

import sys

from shaderkit.cli import main

if __name__ == "__main__":
    sys.exit(main())
