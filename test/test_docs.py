"""The documentation stays true: one source for every parameter (the code's table, config/*.yaml and doc/nodes.md
agree), the README short, every relative link resolving."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from cyl_locator.parameter_files import flatten, parameter_values
from cyl_locator.parameter_spec import Unset

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))
import benchmark_docs  # noqa: E402
import parameter_docs  # noqa: E402


@pytest.mark.parametrize("node", parameter_docs.NODES)
def test_the_shipped_yaml_sets_every_parameter_to_its_default(node):
    shipped = flatten(yaml.safe_load((REPO / "config" / f"{node}.yaml").read_text())["/**"]["ros__parameters"])
    defaults = {p.name: p.default for p in parameter_docs.table(node) if not isinstance(p.default, Unset)}
    assert shipped == defaults


@pytest.mark.parametrize("node", parameter_docs.NODES)
def test_the_simulated_cells_yaml_sets_parameters_the_node_has_to_values_it_takes(node):
    table = {p.name: p for p in parameter_docs.table(node)}
    overrides = parameter_values(REPO / "config" / "sim" / f"{node}.yaml")
    assert overrides and set(overrides) <= set(table), set(overrides) - set(table)
    for name, value in overrides.items():
        p = table[name]
        assert type(value) is type(p.default) and p.problem(value) is None, (name, value)
        assert (p.low is None or value >= p.low) and (p.high is None or value <= p.high), (name, value)


@pytest.mark.parametrize(("tool", "kind", "names"), [
    (parameter_docs, "parameters", parameter_docs.NODES),  # doc/nodes.md: each node's parameter table
    (benchmark_docs, "results", tuple(benchmark_docs.PIECES)),  # doc/benchmarks.md: the results files' figures
])
def test_a_generated_doc_holds_what_its_tool_writes(tool, kind, names):
    result = subprocess.run([sys.executable, tool.__file__, "--check"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    text = tool.DOC.read_text()
    assert all(f"<!-- {kind}: {name} -->" in text for name in names)


def test_a_changed_description_makes_the_doc_stale(monkeypatch):
    text = parameter_docs.DOC.read_text()
    original = parameter_docs.table
    monkeypatch.setattr(parameter_docs, "table", lambda node: tuple(
        p if p.name != "rate_hz" else type(p)(p.name, p.default, "changed", p.low, p.high) for p in original(node)))
    assert parameter_docs.render(text) != text



def test_a_changed_results_file_makes_the_benchmark_doc_stale(tmp_path, monkeypatch):
    for path in benchmark_docs.provenance.RESULTS.glob("*.md"):
        (tmp_path / path.name).write_text(path.read_text().replace("|---|", "|---|\n| changed |", 1))
    text = benchmark_docs.DOC.read_text()
    original = benchmark_docs.figures
    monkeypatch.setattr(benchmark_docs, "figures", lambda name: original(name, tmp_path))
    assert benchmark_docs.render(text) != text


def test_the_readme_is_short():
    assert len((REPO / "README.md").read_text().splitlines()) <= 200


@pytest.mark.parametrize("page", ["README.md", *sorted(p.name for p in (REPO / "doc").glob("*.md"))])
def test_every_relative_link_resolves(page):
    path = REPO / page if page == "README.md" else REPO / "doc" / page
    text = path.read_text()
    missing = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        file, _, anchor = target.partition("#")
        linked = (path.parent / file).resolve()
        if not linked.exists():
            missing.append(target)
        elif anchor and linked.suffix == ".md":
            headings = {re.sub(r"[^\w\- ]", "", h).strip().lower().replace(" ", "-")
                        for h in re.findall(r"^#+ (.+)$", linked.read_text(), re.M)}
            if anchor not in headings:
                missing.append(target)
    assert not missing, missing
