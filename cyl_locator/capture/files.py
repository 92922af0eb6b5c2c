"""Replaying stereo pairs from a folder in the ``cyl-sim`` / ``cyl-locate --dir`` layout.

``DIR/<scene>/left.png`` + ``right.png`` for every sub-folder holding both (sorted by name), or
``DIR/left.png`` + ``right.png`` for a single pair. Images are read unchanged (8 or 16 bit, mono or colour).
"""

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cyl_locator.capture.pair_source import Shot
from cyl_locator.image_io import ImageError, read_image
from cyl_locator.parameter_spec import Param

FILES_PARAMS = (
    Param("files_dir", "", "files source: folder of pairs (<dir>/<scene>/left.png, right.png)", read_only=True),
    Param("files_loop", True, "files source: start again after the last pair"),
)


def pair_folders(root: str | Path) -> list[Path]:
    """The folders of ``root`` (itself or its sub-folders, sorted) that hold left.png and right.png."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such folder")
    candidates = [root] if (root / "left.png").is_file() else sorted(p for p in root.iterdir() if p.is_dir())
    found = [p for p in candidates if (p / "left.png").is_file() and (p / "right.png").is_file()]
    if not found:
        raise FileNotFoundError(f"{root}: no folder with left.png and right.png")
    return found


class FileReplay:
    """Pairs from a folder in order; ``loop`` starts again after the last, else ``next_pair`` returns None."""

    def __init__(self, root: str | Path, loop: bool = True) -> None:
        self.folders = pair_folders(root)
        self.loop = loop
        self._index = 0

    def next_pair(self) -> tuple[np.ndarray, np.ndarray, str] | None:
        """(left, right, scene name) of the next pair, or None once all were played (without ``loop``)."""
        if self._index >= len(self.folders):
            if not self.loop:
                return None
            self._index = 0
        folder = self.folders[self._index]
        self._index += 1
        images = []
        for side in ("left", "right"):
            try:
                images.append(read_image(folder / f"{side}.png"))
            except ImageError as err:
                raise OSError(str(err)) from None
        return images[0], images[1], folder.name


class FilesSource:
    """The camera driver's ``files`` source: ``files_dir`` replayed in order, looping with ``files_loop``."""

    has_ground_truth = False
    paced = False

    def __init__(self, values: dict[str, Any]) -> None:
        if not values["files_dir"]:
            raise ValueError("source 'files' needs files_dir")
        self._replay = FileReplay(values["files_dir"], loop=values["files_loop"])

    def capture(self, now: Callable[[], Any]) -> Shot | None:
        """The next pair, stamped once read; None when all were played (without loop)."""
        pair = self._replay.next_pair()
        return None if pair is None else Shot(pair[0], pair[1], now())

    def configure(self, values: dict[str, Any], changed: set[str]) -> str | None:
        """Follow ``files_loop``."""
        self._replay.loop = values["files_loop"]
        return None

    def close(self) -> None:
        """Nothing to release."""
