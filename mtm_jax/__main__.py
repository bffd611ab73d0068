"""``python -m mtm_jax ...`` is the ``mtm`` command."""

import sys

from mtm_jax.cli import main

sys.exit(main())
