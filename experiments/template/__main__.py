"""``python -m experiments.template CONFIG [--out DIR]``: ``mtm template CONFIG [--out DIR]``."""

import sys

from mtm_jax.tools.cli import main

raise SystemExit(main(["template", *sys.argv[1:]]))
