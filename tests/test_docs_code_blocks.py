"""Docs are tests: every fenced block in docs/*.md says what it is, and what can run, runs.

The info string after the opening fence decides:

- ``python``: executed in a fresh namespace, in a temporary working directory;
- ``bash``: every command's program is ours and takes what the block gives it: the bench script or
  module exists, a ``cogreal`` subcommand exists, a test file exists, and every ``--option`` appears in
  the program's ``--help`` (nothing runs but ``--help``: the commands are minutes-long benchmarks);
- ``json`` (a name may follow): parses (``//`` comments allowed);
- ``text``: a diagram, a grammar or sample output, not code;
- ``<kind> skip: REASON``: needs what a test process does not have (a robot, a GPU); reported skipped.

A block without an info string fails: each new block has to say which of these it is.
"""

from __future__ import annotations

import functools
import json
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
_FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```[ \t]*$", re.S | re.M)
KINDS = {"python", "bash", "json", "text"}


@dataclass(frozen=True)
class Block:
    doc: Path
    line: int
    kind: str
    name: str  # what follows the kind (a json block's name, or "skip: reason")
    code: str

    @property
    def id(self) -> str:
        return f"{self.doc.name}:{self.line}"

    @property
    def skip_reason(self) -> str | None:
        return self.name[len("skip:") :].strip() if self.name.startswith("skip:") else None


def _blocks() -> list[Block]:
    out = []
    for doc in DOCS:
        text = doc.read_text()
        for m in _FENCE.finditer(text):
            kind, _, name = m.group(1).strip().partition(" ")
            out.append(Block(doc, text[: m.start()].count("\n") + 1, kind, name.strip(), m.group(2)))
    return out


BLOCKS = _blocks()


def _of(kind: str) -> list[Block]:
    return [b for b in BLOCKS if b.kind == kind]


def _params(kind: str) -> list[object]:
    return [
        pytest.param(b, id=b.id, marks=pytest.mark.skip(reason=b.skip_reason) if b.skip_reason else ())
        for b in _of(kind)
    ]


def test_every_block_says_what_it_is() -> None:
    unlabelled = [f"{b.id} ({b.kind or 'no info string'})" for b in BLOCKS if b.kind not in KINDS]
    assert not unlabelled, f"label these fences with one of {sorted(KINDS)}: {unlabelled}"
    skips = [b for b in BLOCKS if b.name.startswith("skip")]
    assert all(b.skip_reason for b in skips), [b.id for b in skips if not b.skip_reason]


def test_the_router_entry_point_example_is_among_the_runnable_blocks() -> None:
    runnable = [b for b in _of("python") if b.skip_reason is None]
    assert any(b.doc.name == "router.md" and "Router(" in b.code for b in runnable)
    assert {b.doc.name for b in runnable} >= {"router.md", "tools.md", "robots.md"}


@pytest.mark.parametrize("block", _params("python"))
def test_python_block_runs(block: Block, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    exec(compile(block.code, f"{block.doc} (line {block.line})", "exec"), {"__name__": "docs_block"})


def _jsonc(text: str) -> object:
    return json.loads(re.sub(r"(?m)\s//[^\n\"]*$", "", text))


@pytest.mark.parametrize("block", _params("json"))
def test_json_block_parses(block: Block) -> None:
    value = _jsonc(block.code)
    assert isinstance(value, dict | list)


# -- shell commands -----------------------------------------------------------------------------
def _commands(code: str) -> list[list[str]]:
    """The block's commands as argument lists (continuations joined, comments and env prefixes off)."""
    out = []
    for line in code.replace("\\\n", " ").splitlines():
        words = shlex.split(line, comments=True)
        while words and re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*", words[0]):
            words = words[1:]
        if words:
            out.append(words)
    return out


@functools.cache
def _help(argv: tuple[str, ...]) -> str:
    proc = subprocess.run(
        [sys.executable, *argv, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, f"{' '.join(argv)} --help failed: {proc.stderr[-2000:]}"
    return proc.stdout


def _program(words: list[str]) -> tuple[tuple[str, ...], list[str]]:
    """(how to ask the program for --help, the words after the program)."""
    prog, rest = words[0], words[1:]
    if prog.endswith("/cogreal") or prog == "cogreal":
        subs = [w for w in rest if not w.startswith("-")][:2]  # "bench agent", "map DATASET"
        n = 1 if subs and subs[0] != "bench" else 2
        return ("-m", "server.cli", *subs[:n]), rest
    assert prog.endswith("/python") or prog in ("python", "python3"), f"not a program of this project: {prog}"
    if rest[0] == "-m":
        return ("-m", rest[1]), rest[2:]
    script = ROOT / rest[0]
    assert script.is_file(), f"no script {rest[0]}"
    return (rest[0],), rest[1:]


@pytest.mark.parametrize("block", _params("bash"))
def test_bash_block_names_real_programs_and_options(block: Block) -> None:
    commands = _commands(block.code)
    assert commands
    for words in commands:
        argv, args = _program(words)
        if argv == ("-m", "pytest"):
            paths = [a for a in args if not a.startswith("-")]
            assert paths and all((ROOT / p.split("::")[0]).exists() for p in paths), words
            continue
        text = _help(argv)
        options = {a.split("=", 1)[0] for a in args if a.startswith("--")}
        missing = sorted(o for o in options if not re.search(rf"(?<![\w-]){re.escape(o)}(?![\w-])", text))
        assert not missing, f"{' '.join(words)}: {missing} not in `{' '.join(argv)} --help`"
