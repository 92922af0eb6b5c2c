"""Generated sections of a Markdown page: the text between ``<!-- KIND: NAME -->`` and ``<!-- end KIND -->``.

Shared by tools/parameter_docs.py (doc/nodes.md) and tools/benchmark_docs.py (doc/benchmarks.md).
"""

import argparse
import re
import sys
from collections.abc import Callable
from pathlib import Path


def section_pattern(kind: str) -> re.Pattern:
    """The markers of a generated section: group 2 is its name, group 3 its text."""
    return re.compile(rf"(<!-- {kind}: ([\w-]+) -->\n)(.*?)(<!-- end {kind} -->)", re.S)


def render(text: str, pattern: re.Pattern, body: Callable[[str], str]) -> str:
    """``text`` with every section's text replaced by ``body(name)``."""
    return pattern.sub(lambda m: m.group(1) + body(m.group(2)) + m.group(4), text)


def main(argv: list[str] | None, doc: Path, render_text: Callable[[str], str], description: str,
         command: str) -> int:
    """Rewrite ``doc``, or with ``--check`` say whether it is current (exit 1 if not, naming ``command``)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--check", action="store_true", help="do not write; exit 1 if the file is out of date")
    args = parser.parse_args(argv)
    text = doc.read_text(encoding="utf-8")
    new = render_text(text)
    if args.check:
        if new != text:
            print(f"{doc} is out of date: run {command}", file=sys.stderr)
            return 1
        return 0
    doc.write_text(new, encoding="utf-8")
    return 0
