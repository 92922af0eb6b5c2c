"""Write each node's parameter table into doc/nodes.md, from the node's own ``parameter_table()``.

``python tools/parameter_docs.py`` rewrites the text between ``<!-- parameters: NODE -->`` and
``<!-- end parameters -->``; ``--check`` only says whether the file is current (exit 1 if not). The tests
run the check, so the document, the code and config/*.yaml cannot drift apart.
"""

import importlib
import sys
from pathlib import Path

import doc_sections

from cyl_locator.parameter_spec import Param, Unset, value_text

NODES = ("camera_driver", "locator", "recognizer", "grasp")
DOC = Path(__file__).resolve().parents[1] / "doc" / "nodes.md"
SECTION = doc_sections.section_pattern("parameters")


def table(node: str) -> tuple[Param, ...]:
    """The node's parameters, from its module."""
    return importlib.import_module(f"cyl_locator.nodes.{node}").parameter_table()


def _default(p: Param) -> str:
    return "unset (`[]`)" if isinstance(p.default, Unset) else f"`{value_text(p.default)}`"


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
    return doc_sections.render(text, SECTION, markdown)


def main(argv: list[str] | None = None) -> int:
    """Rewrite doc/nodes.md, or with ``--check`` say whether it is current."""
    return doc_sections.main(argv, DOC, render, __doc__.splitlines()[0], "python tools/parameter_docs.py")


if __name__ == "__main__":
    sys.exit(main())
