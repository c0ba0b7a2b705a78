"""``python -m blender_hierneat.sim <command>``: see ``cli.py``."""

import sys

from .cli import main

sys.exit(main())
