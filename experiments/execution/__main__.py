"""``python -m experiments.execution CONFIG [--out DIR]``."""

from experiments.execution import main

raise SystemExit(main())
