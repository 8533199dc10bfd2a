"""``python -m vigs_jax ...`` = the ``vigs`` command (for notebooks and environments without the script on PATH)."""
import sys

from .cli import main

sys.exit(main())
