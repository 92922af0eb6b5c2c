"""Every figure from the code it describes: each results file in bench/results names the commit it measured, and
no later commit changed the code its bench measures (the bench's ``MEASURES``). The rule itself is tested on a
git repository made here, so it holds whatever the committed results are."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
import provenance  # noqa: E402

HELPERS = {"provenance.py", "peers.py", "fuzz_targets.py"}  # imported by benches, not run as one
BENCHES = sorted(p.name for p in (REPO / "bench").glob("*.py") if p.name not in HELPERS)
RESULTS = sorted(p.name for p in provenance.RESULTS.iterdir() if p.suffix in {".json", ".md"})


def measures(bench: str) -> tuple[str, ...]:
    """A bench's ``MEASURES``, read from its source (importing it would need ROS, Open3D or Mitsuba)."""
    tree = ast.parse((REPO / bench).read_text())
    found = [node.value for node in tree.body if isinstance(node, ast.Assign)
             and any(isinstance(t, ast.Name) and t.id == "MEASURES" for t in node.targets)]
    assert found, f"{bench} declares no MEASURES"
    return ast.literal_eval(found[0])


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True, text=True,
                          timeout=60).stdout.strip()


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    """A repository with the code measured, a bench and an unrelated file, one commit."""
    git(tmp_path, "init", "-q")
    git(tmp_path, "config", "user.email", "t@example.com")
    git(tmp_path, "config", "user.name", "t")
    git(tmp_path, "config", "commit.gpgsign", "false")
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "a.py").write_text("A = 1\n")
    (tmp_path / "bench.py").write_text("MEASURES = ('core/',)\n")
    (tmp_path / "other.py").write_text("B = 1\n")
    commit(tmp_path, "first")
    return tmp_path


def commit(repo: Path, message: str) -> str:
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", message)
    return git(repo, "rev-parse", "HEAD")


def test_a_record_names_the_commit_date_cpu_and_a_clean_tree(repo):
    record = provenance.record(str(repo / "bench.py"), ("core/",), repo)
    assert record["commit"] == git(repo, "rev-parse", "HEAD") and record["clean"] and record["changed"] == []
    assert record["bench"] == "bench.py" and record["date"] and record["cpu"] and record["cores"] >= 1
    (repo / "core" / "a.py").write_text("A = 2\n")
    (repo / "new.py").write_text("")
    assert provenance.record(str(repo / "bench.py"), ("core/",), repo)["changed"] == ["core/a.py", "new.py"]


def test_figures_go_stale_when_the_code_they_measure_changes_after_them(repo):
    measured = provenance.record(str(repo / "bench.py"), ("core/",), repo)
    assert provenance.stale(measured, ("core/",), repo) is None
    (repo / "other.py").write_text("B = 2\n")
    commit(repo, "unrelated")
    assert provenance.stale(measured, ("core/",), repo) is None
    (repo / "core" / "a.py").write_text("A = 2\n")
    changed = commit(repo, "the measured code")
    assert "changed the code it measures" in provenance.stale(measured, ("core/",), repo)
    remeasured = provenance.record(str(repo / "bench.py"), ("core/",), repo)
    assert remeasured["commit"] == changed and provenance.stale(remeasured, ("core/",), repo) is None


def test_figures_without_a_commit_or_from_uncommitted_code_are_stale(repo):
    assert provenance.stale(None, ("core/",), repo) == "it names no commit"
    assert provenance.stale({"commit": None}, ("core/",), repo) == "it names no commit"
    assert "not in this repository" in provenance.stale({"commit": "0" * 40}, ("core/",), repo)
    (repo / "core" / "a.py").write_text("A = 3\n")
    dirty = provenance.record(str(repo / "bench.py"), ("core/",), repo)
    assert "uncommitted changes to core/a.py" in provenance.stale(dirty, ("core/",), repo)
    assert provenance.stale(dirty, ("other.py",), repo) is None


def test_a_rerendered_file_keeps_the_measured_commit_and_writes_no_nan(repo, tmp_path):
    measured = provenance.record(str(repo / "bench.py"), ("core/",), repo)
    again = provenance.rerendered(measured, str(provenance.REPO / "bench" / "cell.py"), ("core/",))
    assert again["commit"] == measured["commit"] and again["date"] == measured["date"] and again["rerendered"]
    assert "Re-rendered without measuring" in provenance.sentence(again)
    provenance.write_json(tmp_path / "r.json", {"x": float("nan"), "y": [float("inf"), 1.0], "provenance": again})
    assert (tmp_path / "r.json").read_text().count("null") == 2
    (tmp_path / "r.md").write_text("\n".join(["# r", *provenance.markdown(again)]))
    assert provenance.read(tmp_path / "r.md") == again == provenance.read(tmp_path / "r.json")


@pytest.mark.parametrize("bench", BENCHES)
def test_every_bench_declares_the_code_it_measures(bench):
    declared = measures(f"bench/{bench}")
    assert f"bench/{bench}" in declared
    tracked = set(git(REPO, "ls-files").splitlines()) if provenance.history() else None
    for path in declared:
        assert (REPO / path).exists(), f"{bench}: {path} does not exist"
        if tracked is not None:
            assert any(t == path or t.startswith(path.rstrip("/") + "/") for t in tracked), f"{path} is not tracked"
        assert "provenance.record(__file__, MEASURES)" in (REPO / "bench" / bench).read_text()


@pytest.mark.parametrize("name", RESULTS)
def test_every_results_file_is_from_the_code_it_describes(name):
    if not provenance.history():
        pytest.skip("no git history here (an sdist or a shallow clone): no commit to compare with")
    record = provenance.read(provenance.RESULTS / name)
    assert record and record.get("commit"), f"{name} records no provenance (no commit named): re-run its bench"
    reason = provenance.stale(record, measures(record["bench"]))
    assert reason is None, f"{name} ({record['bench']}): {reason}: re-run it"
