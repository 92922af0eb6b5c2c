"""Write each node's parameter table into doc/nodes.md, from the node's own ``parameter_table()``.

``python tools/parameter_docs.py`` rewrites the text between ``<!-- parameters: NODE -->`` and
``<!-- end parameters -->``; ``--check`` only says whether the file is current (exit 1 if not). The tests
run the check, so the document, the code and config/*.yaml cannot drift apart.
"""

import argparse
import importlib
import re
import sys
from pathlib import Path

from cyl_locator.parameter_spec import Param, Unset

NODES = ("camera_driver", "locator", "recognizer", "grasp")
DOC = Path(__file__).resolve().parents[1] / "doc" / "nodes.md"
SECTION = re.compile(r"(<!-- parameters: (\w+) -->\n)(.*?)(<!-- end parameters -->)", re.S)


def table(node: str) -> tuple[Param, ...]:
    """The node's parameters, from its module."""
    return importlib.import_module(f"cyl_locator.nodes.{node}").parameter_table()


def _default(p: Param) -> str:
    if isinstance(p.default, Unset):
        return "unset (`[]`)"
    if isinstance(p.default, str):
        return f'`"{p.default}"`' if p.default == "" else f"`{p.default}`"
    return f"`{str(p.default).lower() if isinstance(p.default, bool) else p.default}`"


def _allowed(p: Param) -> str:
    if p.choices:
        return " / ".join(f"`{c}`" for c in p.choices)
    if p.low is not None:
        return f"{p.low} … {p.high}"
    return ""


def markdown(node: str) -> str:
    """The node's parameter table in Markdown."""
    rows = ["| parameter | default | allowed | changes at run time | meaning |", "|---|---|---|---|---|"]
    for p in table(node):
        meaning = p.description.replace("|", "\\|").replace("<", "&lt;")
        rows.append(f"| `{p.name}` | {_default(p)} | {_allowed(p)} | {'no' if p.read_only else 'yes'} | {meaning} |")
    return "\n".join(rows) + "\n"


def render(text: str) -> str:
    """``text`` with every node's table between its markers regenerated."""
    def fill(match: re.Match) -> str:
        return match.group(1) + markdown(match.group(2)) + match.group(4)
    return SECTION.sub(fill, text)


def main(argv: list[str] | None = None) -> int:
    """Rewrite doc/nodes.md, or with ``--check`` say whether it is current."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="do not write; exit 1 if the file is out of date")
    args = parser.parse_args(argv)
    text = DOC.read_text(encoding="utf-8")
    new = render(text)
    if args.check:
        if new != text:
            print(f"{DOC} is out of date: run python tools/parameter_docs.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
