"""Where the package's shipped configuration lives, without importing ROS.

Order: ``$CYL_LOCATOR_CONFIG_DIR``; the source tree's ``config/`` (editable install, checkout);
``<prefix>/share/cyl_locator/config`` of a colcon / ament install.
"""

import os
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def config_dir() -> Path:
    """The directory holding the shipped YAML files (stereo.yaml, parts.yaml, sim.yaml...)."""
    candidates = []
    if os.environ.get("CYL_LOCATOR_CONFIG_DIR"):
        candidates.append(Path(os.environ["CYL_LOCATOR_CONFIG_DIR"]))
    candidates.append(_PACKAGE_DIR.parent / "config")
    # <prefix>/lib/pythonX.Y/site-packages/cyl_locator -> <prefix>/share/cyl_locator/config
    if len(_PACKAGE_DIR.parents) > 3:
        candidates.append(_PACKAGE_DIR.parents[3] / "share" / "cyl_locator" / "config")
    for candidate in candidates:
        if (candidate / "sim.yaml").is_file():
            return candidate
    raise FileNotFoundError(f"cyl_locator config directory not found; looked in {[str(c) for c in candidates]}")


def config_file(name: str) -> Path:
    """Path of one shipped config file, e.g. ``config_file('parts.yaml')``."""
    return config_dir() / name
