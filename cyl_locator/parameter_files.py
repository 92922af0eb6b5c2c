"""ROS 2 parameter files (the YAML of ``--params-file``) read without ROS: the values they set for a node."""

import re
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


def _sections(tree: dict, path: tuple[str, ...] = ()) -> list[tuple[str, dict]]:
    """(node name pattern, ros__parameters) of every section, the names of nested namespaces joined by /."""
    out = []
    for key, value in tree.items():
        if key == "ros__parameters" and isinstance(value, dict) and path:
            out.append(("/" + "/".join(p.strip("/") for p in path), value))
        elif isinstance(value, dict):
            out += _sections(value, (*path, str(key)))
    return out


def _matches(pattern: str, node: str) -> bool:
    """Whether rcl applies a section named ``pattern`` to the node ``node`` (fully qualified: /ns/name)."""
    regex = "".join("(/[^/]+)*" if part == "**" else "/" + re.escape(part).replace(r"\*", "[^/]*")
                    for part in pattern.strip("/").split("/"))
    return re.fullmatch(regex, node) is not None


def parameter_values(path: str | Path, node: str | None = None) -> dict[str, Any]:
    """The parameters the file sets for the node ``node`` by dotted name, its sections merged in order.

    ``node``: fully qualified (``/stereo/locator``), the sections rcl would apply to it; None: every section.
    YamlError when the file is not a parameter file (OSError when it cannot be read).
    """
    doc = read_yaml(path)
    sections = _sections(doc) if isinstance(doc, dict) else []
    if not sections:
        raise YamlError(f"{path}: not a ROS parameter file (no <node>: ros__parameters: section)")
    values: dict[str, Any] = {}
    for pattern, section in sections:
        if node is None or _matches(pattern, node):
            values.update(flatten(section))
    return values
