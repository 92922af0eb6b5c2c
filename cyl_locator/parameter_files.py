"""ROS 2 parameter files (the YAML of ``--params-file``) read without ROS: the values they set."""

from pathlib import Path
from typing import Any

from cyl_locator.yaml_io import YamlError, read_yaml


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Nested parameter dictionaries as ROS names them: ``{"sim": {"part": x}}`` -> ``{"sim.part": x}``."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def parameter_values(path: str | Path) -> dict[str, Any]:
    """Every parameter the file sets, by its dotted name: each node section's ``ros__parameters`` merged in order.

    YamlError when the file is not a parameter file (OSError when it cannot be read).
    """
    doc = read_yaml(path)
    sections = [v["ros__parameters"] for v in doc.values() if isinstance(v, dict)
                and isinstance(v.get("ros__parameters"), dict)] if isinstance(doc, dict) else []
    if not sections:
        raise YamlError(f"{path}: not a ROS parameter file (no <node>: ros__parameters: section)")
    values: dict[str, Any] = {}
    for section in sections:
        values.update(flatten(section))
    return values
