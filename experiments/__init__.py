"""The paper's figures and comparisons, each driven by a YAML config in ``configs/``."""
