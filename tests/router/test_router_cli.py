"""``cogreal ask`` end to end (router.cli's own parser: ``server.cli`` builds every subcommand's parser,
which imports the mapper; that path is covered by the CLI's own tests)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
from router_scenes import room

from router import cli
from scene_model import open_store


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="cogreal ask")
    cli.add_arguments(parser)
    return cli.run(parser.parse_args(argv[1:]))


@pytest.fixture
def scene_json(tmp_path: Path) -> Path:
    p = tmp_path / "room.json"
    p.write_text(room().model_dump_json())
    return p


def test_ask_with_ray(scene_json: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["ask", "what is that?", "--ray", "4,0.5,1.6,2,2.5,-1.15", "--scene-json", str(scene_json)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["decision"] == {"kind": "tool_call", "name": "describe_object", "arguments": {"object_id": 3}}
    assert out["effect"]["object"]["label"] == "chair"


def test_ask_confirm_releases(scene_json: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ask", "approach the plant", "--scene-json", str(scene_json), "--confirm"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["proposal"]["status"] == "pending" and out["confirmation"]["status"] == "executed"


def test_ask_against_a_store(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    url = f"sqlite:///{tmp_path / 'c.db'}"
    assert main(["ask", "hello", "--db", url]) == 2
    assert "nothing has been published" in capsys.readouterr().err
    s = open_store(url)
    s.publish(room())
    s.close()
    assert main(["ask", "count the chairs", "--db", url, "--no-execute"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["decision"]["arguments"] == {"label": "chair"}


def test_bad_ray(scene_json: Path) -> None:
    with pytest.raises(SystemExit):
        main(["ask", "go there", "--ray", "1,2", "--scene-json", str(scene_json)])
