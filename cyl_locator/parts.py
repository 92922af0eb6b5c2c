"""The part table (``config/parts.yaml``): one parser and one type for the locator, the recognizer and the simulator.

Each entry is a cylindrical part standing on its end face; lengths in metres, albedos as reflectances
(0..1). A malformed table is a ``PartTableError`` naming the file, the entry and the field.
"""

from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path

from cyl_locator.paths import config_file
from cyl_locator.yaml_io import YamlError, read_yaml

REQUIRED = ("radius",)


class PartTableError(ValueError):
    """A part table that cannot be used; the message says where and why."""


@dataclass(frozen=True)
class Part:
    """A cylindrical part; its end face is at axial position 0, the body behind it (metres)."""

    name: str
    radius: float                # outer radius of the end face (rim)
    fillet_radius: float = 0.0   # the rounded edge between end face and side surface
    bore_radius: float = 0.0     # central bore (0: none)
    length: float = 0.1          # axial length behind the end face
    albedo: float = 0.8          # diffuse reflectance of the end face
    side_albedo: float = 0.7     # ... of the side surface
    ring_period: float = 0.0     # radial period of the wound layers seen on the face
    ring_contrast: float = 0.0   # their depth
    label_radius: float = 0.0    # printed paper label on the face out to this radius (0: none)
    label_albedo: float = 0.85   # the label's paper; its print (glyph blocks) has ink_albedo
    ink_albedo: float = 0.08

    @property
    def flat_radius(self) -> float:
        """Radius where the flat face ends and the rounded edge begins."""
        return self.radius - self.fillet_radius


_FIELDS = tuple(f.name for f in fields(Part) if f.name != "name")


def _part(source: str, name: object, spec: object) -> Part:
    where = f"{source}: part {name!r}"
    if not isinstance(spec, dict):
        raise PartTableError(f"{where}: expected a mapping of {', '.join(_FIELDS)}")
    unknown = sorted(set(map(str, spec)) - set(_FIELDS))
    if unknown:
        raise PartTableError(f"{where}: unknown field(s) {', '.join(unknown)} (known: {', '.join(_FIELDS)})")
    missing = [k for k in REQUIRED if k not in spec]
    if missing:
        raise PartTableError(f"{where}: needs {', '.join(missing)}")
    values = {}
    for key, value in spec.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value < 10.0:
            raise PartTableError(f"{where}: {key} must be a number in [0, 10) (metres or a reflectance), got "
                                 f"{value!r}")
        values[key] = float(value)
    part = Part(name=str(name), **values)
    if not part.radius > 0 or part.fillet_radius >= part.radius or part.bore_radius >= part.flat_radius:
        raise PartTableError(f"{where}: needs radius > fillet_radius and a bore inside the flat face (radius "
                             f"{part.radius}, fillet_radius {part.fillet_radius}, bore_radius {part.bore_radius})")
    return part


@lru_cache(maxsize=8)
def _load(path: str, stamp: tuple[int, int]) -> tuple[Part, ...]:
    try:
        doc = read_yaml(path)
    except YamlError as err:
        raise PartTableError(str(err)) from None
    table = doc.get("parts") if isinstance(doc, dict) else None
    if not isinstance(table, dict) or not table:
        raise PartTableError(f"{path}: expected 'parts:' with one mapping per part (name: {{radius: ..}})")
    return tuple(_part(path, name, spec) for name, spec in table.items())


def load_parts(path: str | Path | None = None) -> dict[str, Part]:
    """The part table (``config/parts.yaml`` by default), in file order; OSError if unreadable."""
    path = Path(path or config_file("parts.yaml"))
    stat = path.stat()  # a changed file is read again
    return {part.name: part for part in _load(str(path), (stat.st_mtime_ns, stat.st_size))}
