"""Write the figures of doc/benchmarks.md from the results files in bench/results, each naming its commit and date.

``python tools/benchmark_docs.py`` rewrites the text between ``<!-- results: NAME -->`` and ``<!-- end results
-->``: the provenance of bench/results/NAME.md and the tables and lines :data:`PIECES` takes from it, as the
bench wrote them. ``--check`` only says whether the file is current (exit 1 if not); the tests run it, so the
document cannot say what the results files do not. ``make bench`` and ``make docs`` run it.
"""

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
import doc_sections  # noqa: E402
import provenance  # noqa: E402

DOC = REPO / "doc" / "benchmarks.md"
SECTION = doc_sections.section_pattern("results")
# per section: the results file and its pieces, (the line to look after, how the piece's first line starts); a
# piece runs to the next blank line
PIECES = {
    "locator": ("locator", (("## Issue 28's targets", "|"), ("### The same pairs, every coarse line", "|"),
                            ("## default family: in-range", "|"),
                            ("## randomized family: randomised, in range", "|"),
                            ("## randomized family: randomised, held-out", "|"), ("", "Median stage times"))),
    "ros_pipeline": ("ros_pipeline", (("", "|"),)),
    "recognition": ("recognition", (("", "|"), ("", "Time per scene"))),
    "icp_open3d": ("icp_open3d", (("", "|"),)),
    "overview": ("overview", (("", "|"), ("", "The second overview"))),
    "cell": ("cell", (("## Targets", "|"), ("## Per cell", "|"))),
    "cell-drift": ("cell", (("## Calibration drift", "|"), ("With `skew_gap_warn_m`", "- "))),
    "sim_render": ("sim_render", (("", "|"),)),
    "fuzz": ("fuzz", (("", "|"), ("", "**"))),
    "bag_replay": ("bag_replay", (("", "|"),)),
    "ursim_clock": ("ursim_clock", (("", "|"),)),
}


def piece(text: str, after: str, start: str) -> list[str]:
    """A block of lines (to a blank line) of a results file, or none.

    Its first line starts with ``start`` and follows the line starting with ``after`` (the top if empty); a heading
    there comes first, in bold.
    """
    lines = text.splitlines()
    first = next((i for i, line in enumerate(lines) if line.startswith(after)), None) if after else 0
    if first is None:
        return []
    begin = next((i for i in range(first, len(lines)) if lines[i].startswith(start)), None)
    if begin is None:
        return []
    end = next((i for i in range(begin, len(lines)) if not lines[i].strip()), len(lines))
    caption = [f"**{lines[first].lstrip('# ')}**", ""] if after.startswith("#") else []
    return caption + lines[begin:end]


def figures(name: str, results: Path = provenance.RESULTS) -> str:
    """A section's generated text: where its figures come from, then its pieces of the results file."""
    stem, pieces = PIECES[name]
    path = results / f"{stem}.md"
    link = f"[`bench/results/{stem}.md`](../bench/results/{stem}.md)"
    if not path.exists():
        return f"No results yet: {link} is written by `bench/{stem}.py`.\n"
    text = path.read_text()
    out = [f"From {link}. {provenance.sentence(provenance.read(path))}"]
    for after, start in pieces:
        block = piece(text, after, start)
        if block:
            out += ["", *block]
    return "\n".join(out) + "\n"


def render(text: str) -> str:
    """``text`` with every section between its markers regenerated."""
    return doc_sections.render(text, SECTION, figures)


def main(argv: list[str] | None = None) -> int:
    """Rewrite doc/benchmarks.md, or with ``--check`` say whether it is current."""
    return doc_sections.main(argv, DOC, render, __doc__.splitlines()[0], "python tools/benchmark_docs.py")


if __name__ == "__main__":
    sys.exit(main())
