"""Where a results file's figures come from: the commit measured, the date, the CPU and a clean work tree.

Each bench declares ``MEASURES``, the paths of the code its figures describe, calls :func:`record` before it
measures, and writes the record into its results: JSON through :func:`write_json` under ``"provenance"``,
Markdown through :func:`markdown`. :func:`stale` says why a record no longer describes the code it names
(test/test_bench_provenance.py asks it of every results file); :func:`rerendered` marks a file re-rendered
from a saved measurement without measuring again.
"""

import json
import math
import os
import platform
import re
import subprocess
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results"
OUTPUT = "bench/results"  # what benches write: a change there does not make the tree unclean
COMMENT = re.compile(r"<!-- provenance: (\{.*\}) -->")


def git(repo: Path, *args: str) -> str | None:
    """``git args`` in ``repo``: its output, or None when git fails or is missing."""
    try:
        done = subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, timeout=60, check=False)
    except OSError:
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def history(repo: Path = REPO) -> bool:
    """Whether ``repo`` is the top of a git work tree with its full history (not an sdist, not shallow)."""
    top = git(repo, "rev-parse", "--show-toplevel")
    return top is not None and Path(top).resolve() == repo.resolve() and git(
        repo, "rev-parse", "--is-shallow-repository") == "false"


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what the platform says."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        text = ""
    found = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
    return found.group(1).strip() if found else platform.processor() or platform.machine()


def record(bench: str, measures: Sequence[str], repo: Path = REPO) -> dict:
    """The provenance of a run of ``bench`` (its file) starting now, on the code in ``repo``."""
    changed = set((git(repo, "diff", "--name-only", "HEAD", "--", ".", f":(exclude){OUTPUT}") or "").split())
    changed |= set((git(repo, "ls-files", "--others", "--exclude-standard", "--", ".", f":(exclude){OUTPUT}")
                    or "").split())
    return {"bench": Path(bench).resolve().relative_to(repo.resolve()).as_posix(), "measures": list(measures),
            "commit": git(repo, "rev-parse", "HEAD"), "clean": not changed, "changed": sorted(changed),
            "date": datetime.now(UTC).isoformat(timespec="seconds"), "cpu": cpu_model(), "cores": os.cpu_count(),
            "platform": platform.platform(), "python": platform.python_version()}


def rerendered(saved: dict | None, bench: str, measures: Sequence[str]) -> dict:
    """A saved measurement's provenance (``{}`` if it had none) marked as re-rendered now, not measured."""
    now = record(bench, measures)
    return {**(saved or {}), "rerendered": {key: now[key] for key in ("commit", "clean", "date")}}


def finite(value: object) -> object:
    """``value`` with every NaN or infinity in it replaced by None (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def write_json(path: Path, data: dict, indent: int = 1) -> None:
    """Write strict JSON (NaN and infinities as null)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(finite(data), indent=indent, allow_nan=False) + "\n")


def sentence(prov: dict | None) -> str:
    """One line for a reader: which commit, when, on what, and whether re-rendered since."""
    prov = prov or {}
    if prov.get("commit"):
        tree = "work tree clean" if prov["clean"] else f"uncommitted changes: {', '.join(prov['changed'])}"
        text = (f"Measured at commit {prov['commit'][:10]} ({tree}) on {prov['date'][:10]}; {prov['cpu']}, "
                f"{prov['cores']} cores; Python {prov['python']}.")
    else:
        text = "Commit measured: not recorded."
    again = prov.get("rerendered")
    if again:
        text += f" Re-rendered without measuring at {(again['commit'] or 'no commit')[:10]} on {again['date'][:10]}."
    return text


def markdown(prov: dict | None) -> list[str]:
    """The lines a Markdown results file carries: :func:`sentence` and the record itself, as a comment."""
    return [sentence(prov), "", f"<!-- provenance: {json.dumps(prov or {}, allow_nan=False)} -->"]


def read(path: Path) -> dict | None:
    """The provenance a results file (JSON or Markdown) records, or None."""
    text = path.read_text()
    if path.suffix == ".json":
        data = json.loads(text)
        return data.get("provenance") if isinstance(data, dict) else None
    found = COMMENT.search(text)
    return json.loads(found.group(1)) or None if found else None


def _under(path: str, measures: Sequence[str]) -> bool:
    return any(path == m.rstrip("/") or path.startswith(m.rstrip("/") + "/") for m in measures)


def stale(prov: dict | None, measures: Sequence[str], repo: Path = REPO) -> str | None:
    """Why figures with provenance ``prov`` do not describe the code at ``measures`` in ``repo``; None if they do.

    Stale: no commit named, a commit not in the history, a later commit that changed a measured path (its last
    change is not an ancestor of the commit measured), or uncommitted changes to a measured path at the time.
    """
    commit = (prov or {}).get("commit")
    if not commit:
        return "it names no commit"
    if git(repo, "cat-file", "-e", f"{commit}^{{commit}}") is None:
        return f"commit {commit[:10]} is not in this repository"
    last = git(repo, "log", "-1", "--format=%H", "--", *measures)
    if not last:
        return f"no commit touches {', '.join(measures)}"
    if git(repo, "merge-base", "--is-ancestor", last, commit) is None:
        return f"measured at {commit[:10]}, but {last[:10]} changed the code it measures since"
    dirty = [p for p in prov.get("changed", []) if _under(p, measures)]
    if dirty:
        return f"measured with uncommitted changes to {', '.join(dirty)}"
    return None
