"""The part table: one parser for the locator, the recognizer and the simulator; malformed tables named."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cyl_locator.locate.config import load_part_models
from cyl_locator.parts import PartTableError, load_parts


def test_the_shipped_table_serves_the_locator_and_the_simulator():
    parts = load_parts()
    assert list(parts) == ["unwinding_disk", "cloth_roll", "bobbin"]
    bobbin = parts["bobbin"]
    assert (bobbin.radius, bobbin.fillet_radius, bobbin.bore_radius, bobbin.length) == (0.035, 0.002, 0.011, 0.12)
    assert bobbin.flat_radius == pytest.approx(0.033)
    models = load_part_models()
    assert {name: (m.radius, m.fillet) for name, m in models.items()} == {
        name: (p.radius, p.fillet_radius) for name, p in parts.items()}


def test_a_changed_file_is_read_again(tmp_path):
    path = tmp_path / "parts.yaml"
    path.write_text("parts: {a: {radius: 0.05}}")
    assert load_parts(path)["a"].radius == 0.05
    path.write_text("parts: {a: {radius: 0.06, fillet_radius: 0.002}, b: {radius: 0.02}}")
    assert {n: p.radius for n, p in load_parts(path).items()} == {"a": 0.06, "b": 0.02}


@pytest.mark.parametrize(("text", "words"), [
    ("parts: {a: {radius: [0.05", "not valid YAML"),
    ("parts: [bobbin, roll]", "expected 'parts:'"),
    ("parts: {}", "expected 'parts:'"),
    ("- 1", "expected 'parts:'"),
    ("parts: {a: 0.05}", "part 'a': expected a mapping"),
    ("parts: {a: {fillet_radius: 0.002}}", "part 'a': needs radius"),
    ("parts: {a: {radius: 0.05, colour: red}}", "unknown field(s) colour"),
    ("parts: {a: {radius: big}}", "radius must be a number"),
    ("parts: {a: {radius: .nan}}", "radius must be a number"),
    ("parts: {a: {radius: 0.05, length: -1}}", "length must be a number"),
    ("parts: {a: {radius: 0.05, fillet_radius: 0.06}}", "needs radius > fillet_radius"),
    ("parts: {a: {radius: 0.05, bore_radius: 0.05}}", "a bore inside the flat face"),
])
def test_a_malformed_table_is_a_clear_error(tmp_path, text, words):
    path = tmp_path / "parts.yaml"
    path.write_text(text)
    with pytest.raises(PartTableError) as err:
        load_parts(path)
    assert words in str(err.value) and str(path) in str(err.value)


def test_cyl_locate_reports_a_malformed_table_without_a_traceback(tmp_path):
    (tmp_path / "parts.yaml").write_text("parts: [bobbin]")
    exe = Path(sys.executable).parent / "cyl-locate"
    done = subprocess.run([exe, "--parts", str(tmp_path / "parts.yaml"), "--left", "l.png", "--right", "r.png"],
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "expected 'parts:'" in json.loads(done.stdout.strip().splitlines()[-1])["error"]
