"""``cogreal bench agent --journal``: each case's row is written as it is scored, and a killed run
resumes after the cases it measured (a torn last line is ignored); the LLM flags are typed and
refused with the flag's name."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from eval_corpus import EvalScene
from eval_corpus._cases import Case
from sandbox import RouterAgent, run_cases
from sandbox._run import read_journal
from sandbox.cli import add_arguments, run


class Counting(RouterAgent):
    asked: list[str] = []  # noqa: RUF012 (one list across the instances the run makes)

    def decide(self, utterance, grounding, history, scene_version, world):  # type: ignore[no-untyped-def]
        Counting.asked.append(utterance)
        return super().decide(utterance, grounding, history, scene_version, world)


def test_a_killed_run_resumes_after_what_it_measured(
    scenes: dict[str, EvalScene], cases: list[Case], tmp_path: Path
) -> None:
    sample = cases[::150][:6]
    journal = tmp_path / "rows" / "cases.journal.jsonl"
    Counting.asked = []
    first, _ = run_cases(sample, scenes, lambda: Counting("rules"), progress=False, journal=journal)
    assert len(Counting.asked) == len(sample)
    lines = journal.read_text().splitlines()
    assert sorted(json.loads(x)["id"] for x in lines) == sorted(c.id for c in sample)  # in run order
    # the run was killed after three cases, in the middle of writing the fourth
    journal.write_text("\n".join(lines[:3]) + "\n" + lines[3][: len(lines[3]) // 2])
    Counting.asked = []
    again, _ = run_cases(sample, scenes, lambda: Counting("rules"), progress=False, journal=journal)
    done = {json.loads(x)["utterance"] for x in lines[:3]}
    assert sorted(Counting.asked) == sorted(c.utterance for c in sample if c.utterance not in done)
    assert [o.id for o in again] == [c.id for c in sample]  # type: ignore[union-attr]
    assert [(o.full_call, o.effect) for o in again] == [(o.full_call, o.effect) for o in first]  # type: ignore[union-attr]
    assert sorted(read_journal(journal)) == sorted(c.id for c in sample)
    Counting.asked = []
    run_cases(sample, scenes, lambda: Counting("rules"), progress=False, journal=journal)
    assert Counting.asked == []  # everything measured: nothing runs again


def _cli(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return run(p.parse_args(argv))


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["--router", "rules", "--llm-timeout", "5"], "need --router llm"),
        (["--router", "llm", "--llm-retries", "9"], "--llm-retries"),
        (["--router", "llm", "--llm-timeout", "0"], "--llm-timeout"),
        (["--router", "llm", "--llm-max-tokens", "2"], "--llm-max-tokens"),
    ],
)
def test_bad_llm_flags_are_refused_by_name(
    argv: list[str], said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _cli(["agent", *argv, "--limit", "1", "--no-progress", "--out", str(tmp_path / "o")]) == 2
    assert said in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before anything ran or was written


def test_llm_flags_reach_the_router_config() -> None:
    a = RouterAgent("llm", llm={"timeout_s": 7.5, "max_retries": 0, "max_tokens": 100})
    assert (a.config.llm.timeout_s, a.config.llm.max_retries, a.config.llm.max_tokens) == (7.5, 0, 100)
    assert a.config.mode == "llm"
