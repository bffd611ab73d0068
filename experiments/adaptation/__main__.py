"""``python -m experiments.adaptation CONFIG [--out DIR]``: ``mtm adapt CONFIG [--out DIR]``."""

import sys

from mtm_jax.tools.cli import main

raise SystemExit(main(["adapt", *sys.argv[1:]]))
