"""The one YAML reader of the package: a size limit, the C parser, no aliases, a bounded nesting depth.

Every YAML file the package reads (calibrations, part tables, pose lists, the simulator's configuration)
goes through :func:`read_yaml`, so a hostile file is an error naming it, never a hang, a memory blow-up
(an alias bomb) or a RecursionError (deep nesting).
"""

import stat
from pathlib import Path

import yaml

MAX_BYTES = 4_000_000  # the largest shipped file is a few kB; a board-view pose list of 1000 views ~ 200 kB
MAX_DEPTH = 32
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class YamlError(ValueError):
    """A file that is not acceptable YAML; the message names the file and the problem."""


def parse_yaml(text: str, source: str = "<text>") -> object:
    """The document in ``text`` (plain data: mappings, lists, scalars); YamlError if refused."""
    depth = 0
    try:
        for event in yaml.parse(text, Loader=_LOADER):
            if isinstance(event, yaml.AliasEvent):
                raise YamlError(f"{source}: YAML aliases (*{event.anchor}) are not accepted")
            if isinstance(event, yaml.MappingStartEvent | yaml.SequenceStartEvent):
                depth += 1
                if depth > MAX_DEPTH:
                    raise YamlError(f"{source}: nested deeper than {MAX_DEPTH} levels")
            elif isinstance(event, yaml.MappingEndEvent | yaml.SequenceEndEvent):
                depth -= 1
        return yaml.load(text, Loader=_LOADER)
    except yaml.YAMLError as err:
        raise YamlError(f"{source}: not valid YAML: {err}") from None


def read_yaml(path: str | Path) -> object:
    """The document of the YAML file ``path``; YamlError (too large, not a file, not UTF-8, not YAML) or OSError."""
    path = Path(path)
    info = path.stat()
    if not stat.S_ISREG(info.st_mode):
        raise YamlError(f"{path}: not a regular file")
    if info.st_size > MAX_BYTES:
        raise YamlError(f"{path}: {info.st_size} bytes, larger than the {MAX_BYTES} a YAML file here may have")
    with path.open("rb") as stream:
        data = stream.read(MAX_BYTES + 1)
    if len(data) > MAX_BYTES:
        raise YamlError(f"{path}: larger than the {MAX_BYTES} bytes a YAML file here may have")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise YamlError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    return parse_yaml(text, str(path))
