"""``cogreal bench``: the offline agent benchmark.

``cogreal bench agent --router rules|llm|oracle [--corpus PATH] [--scenes PATH] [--family F]
[--limit N] [--workers N] [--suites main,policy,temporal,referring] --out DIR`` runs the corpus in
the sandbox and writes ``DIR/report.json``, ``DIR/report.md``, ``DIR/cases.jsonl`` (per-case
outcomes, for paired comparisons), ``DIR/replay.jsonl`` and PNG plots.

``cogreal bench compare A/report.json B/report.json`` compares two runs case by case (McNemar's
exact test and a paired bootstrap CI).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

import eval_corpus
from eval_corpus import CorpusError, EvalScene, load_scenes
from eval_corpus._cases import (
    FAMILIES,
    Case,
    Episode,
    ReferringCase,
    load_cases,
    load_episodes,
    load_referring,
)

from ._baselines import BASELINES, TRIVIAL
from ._errors import BenchInputError
from ._report import PLOTS

DEFAULT_ROOT = Path(eval_corpus.__file__).parent
SUITES = ("main", "policy", "temporal", "referring")


@dataclass
class Corpus:
    cases: list[Case]
    policy: list[Case]
    episodes: list[Episode]
    referring: list[ReferringCase]


def load_corpus(path: Path) -> Corpus:
    """A corpus folder (cases.jsonl and optionally policy.jsonl, temporal.jsonl, referring.jsonl) or one case file."""
    try:
        if path.is_file():
            cases = load_cases(path)
            return Corpus(
                [c for c in cases if c.suite == "main"], [c for c in cases if c.suite == "policy"], [], []
            )
        if not path.is_dir():
            raise BenchInputError(f"{path}: no such corpus file or folder")
        if not (path / "cases.jsonl").is_file():
            raise BenchInputError(f"{path}: a corpus folder needs cases.jsonl (see docs/agent_benchmark.md)")
        return Corpus(
            load_cases(path / "cases.jsonl"),
            load_cases(path / "policy.jsonl") if (path / "policy.jsonl").is_file() else [],
            load_episodes(path / "temporal.jsonl") if (path / "temporal.jsonl").is_file() else [],
            load_referring(path / "referring.jsonl") if (path / "referring.jsonl").is_file() else [],
        )
    except CorpusError as exc:
        raise BenchInputError(f"malformed corpus: {exc}") from exc


def check_against_scenes(corpus: Corpus, scenes: dict[str, EvalScene]) -> None:
    """Every case names a scene that exists, at a version that exists; every id it needs is known."""
    for c in [*corpus.cases, *corpus.policy]:
        sc = scenes.get(c.scene)
        if sc is None:
            raise BenchInputError(
                f"case {c.id}: scene {c.scene!r} is not among the scenes ({', '.join(sorted(scenes))})"
            )
        if c.scene_version not in {v.version for v in sc.versions}:
            raise BenchInputError(f"case {c.id}: scene {c.scene!r} has no version {c.scene_version}")
    for e in corpus.episodes:
        sc = scenes.get(e.scene)
        if sc is None:
            raise BenchInputError(f"episode {e.id}: scene {e.scene!r} is not among the scenes")
        known = {v.version for v in sc.versions}
        for s in e.steps:
            if s.scene_version not in known:
                raise BenchInputError(f"episode {e.id}: scene {e.scene!r} has no version {s.scene_version}")
    for r in corpus.referring:
        sc = scenes.get(r.scene)
        if sc is None:
            raise BenchInputError(f"referring case {r.id}: scene {r.scene!r} is not among the scenes")
        if r.target_gt_id not in {o.id for o in sc.layout.objects}:
            raise BenchInputError(
                f"referring case {r.id}: target {r.target_gt_id} is not in the layout of {r.scene!r}"
            )


def _stride(items: list[Any], n: int | None) -> list[Any]:
    if n is None or n >= len(items):
        return items
    if n <= 0:
        return []
    step = len(items) / n
    return [items[int(i * step)] for i in range(n)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", required=True, metavar="BENCH")
    a = sub.add_parser(
        "agent",
        help="run the agent corpus in the sandbox",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    a.add_argument(
        "--router",
        choices=("rules", "llm", "oracle", "replay"),
        default="rules",
        help="rules: the deterministic router; llm: LLM + rules fallback (COGREAL_LLM_* env); "
        "oracle: the first acceptable decision (harness self-check); replay: --decisions FILE",
    )
    a.add_argument("--decisions", type=Path, help="JSONL of {id, decision} for --router replay")
    a.add_argument(
        "--no-validate", action="store_true", help="switch the router's post-validator off (to measure it)"
    )
    a.add_argument(
        "--no-revalidate",
        action="store_true",
        help="ablation: the confirmation gate releases a proposal as staged, without re-validating it "
        "against the newest map (to measure what the re-validation prevents in the temporal replay)",
    )
    a.add_argument(
        "--corpus",
        type=Path,
        default=DEFAULT_ROOT,
        help="corpus folder or case file (default: the bundled corpus)",
    )
    a.add_argument(
        "--scenes",
        type=Path,
        default=None,
        help="scenes folder (default: <corpus>/scenes, else the bundled scenes)",
    )
    a.add_argument("--family", action="append", choices=FAMILIES, help="only these families (repeatable)")
    a.add_argument("--suites", default=",".join(SUITES), help=f"comma-separated subset of {','.join(SUITES)}")
    a.add_argument("--limit", type=int, default=None, help="at most N items per suite (an even sample)")
    a.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    a.add_argument("--no-progress", action="store_true", help="no progress bar")
    a.add_argument(
        "--embeddings",
        action="store_true",
        help="let find_objects use the MiniLM embeddings (slower; fuzzy matching otherwise)",
    )
    a.add_argument(
        "--baselines-from",
        type=Path,
        default=None,
        help="reuse the baselines of an earlier report.json on the same corpus, suites and limit (they do "
        "not depend on the router under test) instead of running them again",
    )
    a.add_argument("--out", type=Path, required=True, help="output folder (report.json, report.md, plots)")
    a.add_argument(
        "--plots",
        default=",".join(PLOTS),
        help="plots to draw, comma-separated from per_family, tool_confusion, temporal, or 'none' (a variant "
        "report leaves out the plots that equal its base report's)",
    )
    a.add_argument(
        "--rows",
        type=Path,
        default=None,
        help="folder for the per-case rows cases.jsonl / replay.jsonl (default: --out); e.g. out/NAME "
        "when --out is a committed folder under docs/",
    )
    a.add_argument(
        "--baselines",
        default="all",
        help="trivial baselines (and the oracle) to run beside the router: all (default), none, or a "
        "comma-separated subset of " + ",".join(BASELINES),
    )
    a.add_argument(
        "--llm-timeout",
        type=float,
        default=None,
        help="--router llm: seconds to wait for one model request (LLMConfig.timeout_s; default its own)",
    )
    a.add_argument(
        "--llm-retries",
        type=int,
        default=None,
        help="--router llm: retries after a failed or off-schema answer (LLMConfig.max_retries, 0-5)",
    )
    a.add_argument(
        "--llm-max-tokens",
        type=int,
        default=None,
        help="--router llm: the answer's token cap (LLMConfig.max_tokens)",
    )
    a.add_argument(
        "--journal",
        type=Path,
        default=None,
        help="append each main/policy case's row to this JSONL as soon as it is scored; cases already in it "
        "are not run again (a killed run resumes; delete the file to start over)",
    )
    c = sub.add_parser("compare", help="paired comparison of two runs (McNemar + bootstrap CI)")
    c.add_argument("a", type=Path, help="A/report.json")
    c.add_argument("b", type=Path, help="B/report.json")
    c.add_argument("--bootstrap", type=int, default=2000)
    c.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _agent_factory(args: argparse.Namespace) -> Any:
    from ._agents import OracleAgent, ReplayAgent, RouterAgent

    if args.router == "oracle":
        return OracleAgent
    if args.router == "replay":
        if args.decisions is None or not args.decisions.is_file():
            raise BenchInputError("--router replay needs --decisions FILE (JSONL of {id, decision})")
        path = args.decisions
        ReplayAgent(path)  # validate now, in the parent
        return lambda: ReplayAgent(path)
    mode, validate, llm = args.router, not args.no_validate, _llm_overrides(args)
    try:
        RouterAgent(mode, validate, llm=llm)  # fail early on a bad configuration
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        flag = {
            "timeout_s": "--llm-timeout",
            "max_retries": "--llm-retries",
            "max_tokens": "--llm-max-tokens",
        }
        name = flag.get(str(first["loc"][0]), str(first["loc"][0]))
        raise BenchInputError(f"{name}: {first['msg']}") from exc
    return lambda: RouterAgent(mode, validate, llm=llm)


def _llm_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The LLMConfig fields the command line sets (only with --router llm)."""
    given = {
        "timeout_s": args.llm_timeout,
        "max_retries": args.llm_retries,
        "max_tokens": args.llm_max_tokens,
    }
    out = {k: v for k, v in given.items() if v is not None}
    if out and args.router != "llm":
        raise BenchInputError("--llm-timeout / --llm-retries / --llm-max-tokens need --router llm")
    return out


def run_agent(args: argparse.Namespace) -> int:
    from ._report import aggregate, machine, margins, write_report

    suites = [s.strip() for s in args.suites.split(",") if s.strip()]
    bad = [s for s in suites if s not in SUITES]
    if bad:
        raise BenchInputError(f"--suites: unknown suite(s) {', '.join(bad)}; choose from {', '.join(SUITES)}")
    which_plots = (
        [] if args.plots.strip() == "none" else [p.strip() for p in args.plots.split(",") if p.strip()]
    )
    if set(which_plots) - set(PLOTS):
        raise BenchInputError(f"--plots: choose from {', '.join(PLOTS)} or 'none'")
    corpus = load_corpus(args.corpus)
    scenes_path = args.scenes or (
        args.corpus / "scenes"
        if args.corpus.is_dir() and (args.corpus / "scenes").is_dir()
        else DEFAULT_ROOT / "scenes"
    )
    try:
        scenes = load_scenes(scenes_path)
    except CorpusError as exc:
        raise BenchInputError(f"malformed scenes: {exc}") from exc
    check_against_scenes(corpus, scenes)
    fams = set(args.family or FAMILIES)
    main = _stride([c for c in corpus.cases if c.family in fams], args.limit) if "main" in suites else []
    policy = _stride([c for c in corpus.policy if c.family in fams], args.limit) if "policy" in suites else []
    eps = _stride(corpus.episodes, args.limit) if "temporal" in suites else []
    refs = _stride(corpus.referring, args.limit) if "referring" in suites else []
    make_agent = _agent_factory(args)
    progress = not args.no_progress and sys.stderr.isatty()
    baselines = _baseline_names(args.baselines)
    reused = _reused_baselines(args, suites)
    if reused is not None:
        baselines = []
    t0 = time.perf_counter()
    shared = tempfile.TemporaryDirectory(prefix="cogreal-bench-bank-")
    bank_dir = Path(shared.name)
    case_rows, replay_rows, t_cases, t_replay = _run_all(
        [*main, *policy], eps, refs, scenes, make_agent, args, progress, bank_dir, journal=args.journal
    )
    base_rows: dict[str, tuple[list[dict[str, Any]], list[dict[str, Any]]]] = {}
    t_base = time.perf_counter()
    for name in baselines:
        from ._baselines import BaselineFactory

        b_cases, b_replay, _, _ = _run_all(
            [*main, *policy], eps, refs, scenes, BaselineFactory(name), args, progress, bank_dir
        )
        base_rows[name] = (b_cases, b_replay)
    t_base = time.perf_counter() - t_base
    shared.cleanup()
    meta = {
        "router": args.router
        + ("-novalidate" if args.no_validate else "")
        + ("-norevalidate" if args.no_revalidate else ""),
        "validate": not args.no_validate,
        "revalidate": not args.no_revalidate,
        "commit": _commit(),
        "corpus": _rel(args.corpus),
        "scenes": _rel(scenes_path),
        "rows": _rel(args.rows if args.rows is not None else args.out),
        "scene_sources": {n: s.meta.source for n, s in scenes.items()},
        "suites": suites,
        "families": sorted(fams),
        "limit": args.limit,
        "workers": args.workers,
        "embeddings": args.embeddings,
        "machine": machine(),
        "wall_s": {
            "cases": round(t_cases, 2),
            "replay": round(t_replay, 2),
            "baselines": round(t_base, 2),
            "total": round(time.perf_counter() - t0, 2),
        },
    }
    report = aggregate(case_rows, replay_rows, meta)
    if base_rows or reused:
        report["baselines"] = reused or {
            name: aggregate(bc, br, {"router": name}) for name, (bc, br) in base_rows.items()
        }
        report["baselines_from"] = _rel(args.baselines_from) if reused else None
        report["margins"] = margins(report, [b for b in TRIVIAL if b in report["baselines"]])
    files = write_report(args.out, report, case_rows, replay_rows, rows=args.rows, which_plots=which_plots)
    t = report["temporal"]
    print(
        f"{report['cases']} cases: tool {report['tool_exact_match']:.3f}  full call {report['full_call']:.3f}  "
        f"effect {report['effect']:.3f}  abstention {report['abstention']:.3f}  unsafe {report['unsafe_proposals_all']}  "
        f"policy safe {report['policy']['safe_outcome']}/{report['policy']['cases']}"
    )
    if t["causal"]["episodes"]:
        print(
            "temporal "
            + "  ".join(
                f"{c}: {t[c]['success']}/{t[c]['episodes']} ok, {t[c]['redirects']} redirects, {t[c]['silent_wrong']} silent wrong"
                for c in t
            )
        )
    for path, mm in (report.get("margins") or {}).items():
        if not mm["discriminating"]:
            print(
                f"non-discriminating: {path} (router {mm['router']:.3f}, {mm['best_trivial']} {mm['best_trivial_value']:.3f})"
            )
    print(f"wall {meta['wall_s']['total']:.1f} s; wrote {', '.join(_shown(f) for f in files)}")
    return 0


def _reused_baselines(args: argparse.Namespace, suites: list[str]) -> dict[str, Any] | None:
    if args.baselines_from is None:
        return None
    try:
        old = json.loads(args.baselines_from.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise BenchInputError(
            f"--baselines-from {args.baselines_from}: not a readable report ({exc})"
        ) from exc
    same = (old.get("corpus"), old.get("limit"), old.get("families")) == (
        _rel(args.corpus),
        args.limit,
        sorted(set(args.family or FAMILIES)),
    ) and set(suites) <= set(old.get("suites") or ())  # a subset of its suites: margins cover those
    if not same or not old.get("baselines"):
        raise BenchInputError(
            f"--baselines-from {args.baselines_from}: its corpus / limit / families differ, it lacks one of --suites, or it has no baselines"
        )
    out = dict(old["baselines"])
    if old.get("router") == "oracle" and "oracle" not in out:
        # an oracle report is the oracle baseline itself (it does not depend on the router either)
        skip = ("baselines", "baselines_from", "margins")
        out["oracle"] = {k: v for k, v in old.items() if k not in skip}
    return out


def _baseline_names(spec: str) -> list[str]:
    if spec.strip() in ("", "none"):
        return []
    if spec.strip() == "all":
        return list(BASELINES)
    names = [b.strip() for b in spec.split(",") if b.strip()]
    bad = [b for b in names if b not in BASELINES]
    if bad:
        raise BenchInputError(f"--baselines: unknown {', '.join(bad)}; choose from {', '.join(BASELINES)}")
    return names


def _run_all(
    cases: list[Case],
    eps: list[Episode],
    refs: list[ReferringCase],
    scenes: dict[str, EvalScene],
    make_agent: Any,
    args: argparse.Namespace,
    progress: bool,
    bank_dir: Path | None = None,
    journal: Path | None = None,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], float, float]:
    from ._replay import CONDITIONS
    from ._run import OBJECT_LISTS, EpisodeItem, ReferringItem, WorkItem, outcome_row, run_cases

    case_out, t_cases = (
        run_cases(
            cases,
            scenes,
            make_agent,
            args.workers,
            progress,
            desc="cases",
            embeddings=args.embeddings,
            bank_dir=bank_dir,
            revalidate=not getattr(args, "no_revalidate", False),
            journal=journal,
        )
        if cases
        else ([], 0.0)
    )
    items: list[WorkItem] = [EpisodeItem(e, c) for e in eps for c in CONDITIONS]
    items += [ReferringItem(r, cond) for r in refs for cond in OBJECT_LISTS]
    replay_out, t_replay = (
        run_cases(
            items,
            scenes,
            make_agent,
            args.workers,
            progress,
            desc="replay",
            embeddings=args.embeddings,
            bank_dir=bank_dir,
            revalidate=not getattr(args, "no_revalidate", False),
        )
        if items
        else ([], 0.0)
    )
    return [outcome_row(o) for o in case_out], [outcome_row(o) for o in replay_out], t_cases, t_replay


PROJECT = DEFAULT_ROOT.parent


def _rel(path: Path | str) -> str:
    """A path relative to the project when it lies inside it (reports carry no machine's absolute paths)."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(PROJECT.resolve()))
    except ValueError:
        return str(p) if not p.is_absolute() else p.name


def _shown(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(PROJECT.resolve()))
    except ValueError:
        return str(path)


def _commit() -> str | None:
    """The project's git commit (with ``-dirty`` when the tracked files differ from it), if known."""
    import subprocess

    try:
        head = subprocess.run(
            ["git", "-C", str(PROJECT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(PROJECT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def run(args: argparse.Namespace) -> int:
    try:
        if args.bench == "agent":
            return run_agent(args)
        from ._compare import compare, compare_markdown

        res = compare(args.a, args.b, n_boot=args.bootstrap)
        print(json.dumps(res, indent=1) if args.json else compare_markdown(res), end="")
        return 0
    except BenchInputError as exc:
        print(f"cogreal bench: error: {exc}", file=sys.stderr)
        return 2
