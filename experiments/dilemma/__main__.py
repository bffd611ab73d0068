"""``python -m experiments.dilemma CONFIG [--out DIR]``: ``mtm dilemma CONFIG [--out DIR]``."""

import sys

from mtm_jax.tools.cli import main

raise SystemExit(main(["dilemma", *sys.argv[1:]]))
