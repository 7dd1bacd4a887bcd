"""``python -m shaderkit.cli COMMAND``: the same command line as ``cli.py`` / ``shaderkit``."""

import sys

from shaderkit.cli import main

sys.exit(main())
