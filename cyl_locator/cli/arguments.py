"""The argument parser of every command-line tool: a usage error is one JSON object on stdout and exit 2.

Other software reads the tools' stdout as JSON, so a mistyped option must be JSON too; the usage text
goes to stderr for the person at the terminal.
"""

import argparse
import json
import math
import sys
from collections.abc import Callable
from typing import NoReturn

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2  # done; refused with a reason; unusable input


class JsonArgumentParser(argparse.ArgumentParser):
    """argparse, with errors reported as ``{"ok": false, "error": "usage: ..."}`` (sub-commands included)."""

    def error(self, message: str) -> NoReturn:
        """Report a usage error and exit with status 2."""
        self.print_usage(sys.stderr)
        print(json.dumps({"ok": False, "error": f"usage: {self.prog}: {message}"}), flush=True)
        sys.exit(EXIT_USAGE)


def number(kind: type = float, above: float | None = None, at_least: float | None = None,
           at_most: float | None = None) -> Callable[[str], float]:
    """An argparse type: a finite ``kind`` in the given range (the error says which)."""
    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {'an integer' if kind is int else 'a number'}: {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text}")
        if above is not None and not value > above:
            raise argparse.ArgumentTypeError(f"must be > {above}, got {text}")
        if at_least is not None and value < at_least:
            raise argparse.ArgumentTypeError(f"must be >= {at_least}, got {text}")
        if at_most is not None and value > at_most:
            raise argparse.ArgumentTypeError(f"must be <= {at_most}, got {text}")
        return value
    parse.__name__ = kind.__name__
    return parse
