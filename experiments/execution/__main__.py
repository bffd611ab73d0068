"""``python -m experiments.execution CONFIG [--out DIR]``: ``mtm execute CONFIG [--out DIR]``."""

import sys

from mtm_jax.tools.cli import main

raise SystemExit(main(["execute", *sys.argv[1:]]))
