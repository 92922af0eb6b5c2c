"""Replaying stereo pairs from a folder in the ``cyl-sim`` / ``cyl-locate --dir`` layout.

``DIR/<scene>/left.png`` + ``right.png`` for every sub-folder holding both (sorted by name), or
``DIR/left.png`` + ``right.png`` for a single pair. Images are read unchanged (8 or 16 bit, mono or colour).
"""

from pathlib import Path

import cv2
import numpy as np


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
            image = cv2.imread(str(folder / f"{side}.png"), cv2.IMREAD_UNCHANGED)
            if image is None:
                raise OSError(f"{folder / f'{side}.png'}: unreadable image")
            images.append(image)
        return images[0], images[1], folder.name
