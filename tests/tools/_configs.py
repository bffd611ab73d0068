"""Config files for the tools' tests: a YAML document with some keys changed."""

from pathlib import Path

import yaml


def write_config(tmp_path: Path, name: str, doc: dict, changes: dict) -> Path:
    """Write ``doc`` to ``tmp_path / name`` after applying ``changes``: ``{"a__b": value}``
    sets ``doc["a"]["b"] = value``."""
    for key, value in changes.items():
        *head, last = key.split("__")
        cur = doc
        for h in head:
            cur = cur[h]
        cur[last] = value
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
