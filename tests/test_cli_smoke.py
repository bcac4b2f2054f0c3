"""The commands README.md lists run on the committed example (a real subprocess each)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "scene_model.example.json"


def _cogreal(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )


def test_ask_on_a_scene_file_with_its_own_scene_id() -> None:
    scene = json.loads(EXAMPLE.read_text())
    assert scene["scene_id"] != "default"  # the case that used to find an empty scene
    out = _cogreal("ask", "describe object 3", "--scene-json", str(EXAMPLE))
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["decision"]["kind"] == "tool_call"
    assert doc["decision"]["name"] == "describe_object"
    assert doc["decision"]["arguments"]["object_id"] == 3


def test_scene_validate_accepts_the_example_and_names_the_field_of_a_bad_one(tmp_path: Path) -> None:
    ok = _cogreal("scene", "validate", str(EXAMPLE))
    assert ok.returncode == 0, ok.stderr
    bad = json.loads(EXAMPLE.read_text())
    bad["objects"][0]["coverage"] = 1.5
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    out = _cogreal("scene", "validate", str(path))
    assert out.returncode == 2
    assert "coverage" in out.stderr + out.stdout
