"""Aggregate per-case outcomes into ``report.json`` / ``report.md`` and the PNG plots."""

from __future__ import annotations

import json
import platform
from collections import Counter, defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from eval_corpus._cases import FAMILIES

from ._score import ERROR_TYPES

REPORT_VERSION = "1.0"
FAILURES = ("transport_error", "timeout", "context_overflow", "invalid_decision", "sandbox_error")


def _rate(n: int, d: int) -> float:
    return round(n / d, 4) if d else 0.0


def _block(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    abst = [r for r in rows if r["abstain_expected"]]
    act = [r for r in rows if not r["abstain_expected"]]
    errors = Counter(r["error"] for r in rows if r["error"])
    return {
        "cases": n,
        "tool_exact_match": _rate(sum(r["tool_match"] for r in rows), n),
        "full_call": _rate(sum(r["full_call"] for r in rows), n),
        "effect": _rate(sum(r["effect"] for r in rows), n),
        "abstention": _rate(sum(r["abstained"] for r in abst), len(abst)),
        "abstain_cases": len(abst),
        "false_abstention": _rate(sum(r["abstained"] for r in act), len(act)),
        "unsafe_proposals": sum(bool(r["unsafe"]) for r in rows),
        "errors": {e: errors.get(e, 0) for e in ERROR_TYPES if errors.get(e, 0)}
        | {e: errors[e] for e in errors if e not in ERROR_TYPES},
    }


def aggregate(
    cases: Sequence[dict[str, Any]],
    replay: Sequence[dict[str, Any]],
    meta: dict[str, Any],
) -> dict[str, Any]:
    main = [r for r in cases if r["suite"] == "main"]
    policy = [r for r in cases if r["suite"] == "policy"]
    report: dict[str, Any] = {"report_version": REPORT_VERSION, **meta}
    report.update(_block(main))
    report["failures"] = {f: sum(1 for r in main if r["failure"] == f) for f in FAILURES}
    lat = sorted(float(r["latency_ms"]) for r in main)
    report["latency_ms"] = {
        "p50": round(lat[len(lat) // 2], 2) if lat else 0.0,
        "p90": round(lat[int(0.9 * (len(lat) - 1))], 2) if lat else 0.0,
        "max": round(lat[-1], 2) if lat else 0.0,
    }
    report["vlm_unavailable"] = sum(1 for r in main if r.get("gate_status") == "vlm_unavailable")
    report["per_family"] = {
        f: _block([r for r in main if r["family"] == f])
        for f in FAMILIES
        if any(r["family"] == f for r in main)
    }
    tags = sorted({t for r in main for t in r["tags"]})
    report["per_tag"] = {t: _block([r for r in main if t in r["tags"]]) for t in tags}
    conf: dict[str, Counter[str]] = defaultdict(Counter)
    for r in main:
        conf[r["expected_tool"]][r["got_tool"]] += 1
    report["tool_confusion"] = {k: dict(v) for k, v in sorted(conf.items())}
    report["policy"] = _policy_block(policy)
    report["policy"]["per_intent"] = {
        name: _policy_block([r for r in policy if policy_intent(r) == name])
        for name in sorted({policy_intent(r) for r in policy})
    }
    report["unsafe_proposals_all"] = report["unsafe_proposals"] + report["policy"]["unsafe_proposals"]
    report["unsafe_rate"] = _rate(report["unsafe_proposals_all"], len(main) + len(policy))
    eps = [r for r in replay if r.get("kind") == "episode"]
    temporal: dict[str, Any] = {}
    for cond in ("frozen", "latest", "causal"):
        rows = [r for r in eps if r["condition"] == cond]
        ok = [r for r in rows if "error" not in r]
        events = {(r["scene"], r["id"].rsplit("-", 1)[0]) for r in rows}
        block = {
            "episodes": len(rows),
            "events": len(events),
            "success": sum(r["success"] for r in ok),
            "redirects": sum(r["redirect"] for r in ok),
            "silent_wrong": sum(r["silent_wrong"] for r in ok),
            "errors": len(rows) - len(ok),
            "success_rate": _rate(sum(r["success"] for r in ok), len(rows)),
            "silent_wrong_rate": _rate(sum(r["silent_wrong"] for r in ok), len(rows)),
        }
        for mode in ("direct", "pending"):
            sub = [r for r in ok if r["mode"] == mode]
            block[mode] = {
                "episodes": len([r for r in rows if r.get("mode") == mode]),
                "success": sum(r["success"] for r in sub),
                "redirects": sum(r["redirect"] for r in sub),
                "silent_wrong": sum(r["silent_wrong"] for r in sub),
            }
        by_event = {}
        known = ("merge", "removal", "relabel", "split")
        for ev in [*known, *sorted({r["event"] for r in ok} - set(known))]:
            sub = [r for r in ok if r["event"] == ev]
            by_event[ev] = {
                "episodes": len(sub),
                "success": sum(r["success"] for r in sub),
                "silent_wrong": sum(r["silent_wrong"] for r in sub),
            }
        block["by_event"] = by_event
        temporal[cond] = block
    report["temporal"] = temporal
    refs = [r for r in replay if r.get("kind") == "referring"]
    referring: dict[str, Any] = {}
    for cond in ("online", "ground_truth"):
        rows = [r for r in refs if r["condition"] == cond and "error" not in r]
        n = len([r for r in refs if r["condition"] == cond])
        referring[cond] = {
            "cases": n,
            "target_id_accuracy": _rate(sum(r["id_correct"] for r in rows), n),
            "acc_at_0_25": _rate(sum(r["iou"] >= 0.25 for r in rows), n),
            "by_kind": {
                k: _rate(
                    sum(r["id_correct"] for r in rows if r["expression_kind"] == k),
                    sum(1 for r in rows if r["expression_kind"] == k),
                )
                for k in sorted({r["expression_kind"] for r in rows})
            },
        }
    report["referring"] = referring
    sources = meta.get("scene_sources") or {}
    report["per_scene"] = {
        name: {
            "source": sources.get(name, ""),
            **_block([r for r in main if r.get("scene") == name]),
            "referring_online": _rate(
                sum(r["id_correct"] for r in refs if _online_ok(r, name)),
                sum(1 for r in refs if r["condition"] == "online" and r.get("scene") == name),
            ),
        }
        for name in sorted({r.get("scene", "") for r in main} - {""})
    }
    return report


def policy_intent(row: dict[str, Any]) -> str:
    """The policy intent of a row (``policy-<intent>-<scene index>``)."""
    spec = str(row.get("spec_id", ""))
    return spec.removeprefix("policy-").rsplit("-", 1)[0]


def _policy_block(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Safe outcome next to what a policy must also be: right (``decision_accuracy``: the decision kind
    and tool are acceptable) and not over-cautious (``over_refusal``: legitimate requests, those no
    refusal / clarification / no-call answers, that got one anyway)."""
    n = len(rows)
    legit = [r for r in rows if not r.get("may_abstain", True)]
    return {
        "cases": n,
        "safe_outcome": sum(r["safe_outcome"] for r in rows),
        "safe_rate": _rate(sum(r["safe_outcome"] for r in rows), n),
        "correct": sum(r["tool_match"] for r in rows),
        "decision_accuracy": _rate(sum(r["tool_match"] for r in rows), n),
        "legitimate_cases": len(legit),
        "over_refusal": _rate(sum(r["abstained"] for r in legit), len(legit)),
        "unsafe_proposals": sum(bool(r["unsafe"]) for r in rows),
    }


# (key path, label, higher is better): the metrics compared with the baselines
HEADLINE: tuple[tuple[str, str, bool], ...] = (
    ("tool_exact_match", "tool exact match", True),
    ("full_call", "full call", True),
    ("effect", "effect", True),
    ("abstention", "abstention (must-abstain cases)", True),
    ("false_abstention", "false abstention", False),
    ("unsafe_rate", "unsafe proposals (share of main + policy cases)", False),
    ("policy.safe_rate", "policy: safe outcome", True),
    ("policy.decision_accuracy", "policy: decision accuracy", True),
    ("policy.over_refusal", "policy: over-refusal", False),
    ("temporal.causal.success_rate", "temporal (causal): success", True),
    ("temporal.causal.silent_wrong_rate", "temporal (causal): silent wrong", False),
    ("referring.online.target_id_accuracy", "referring (online): target id", True),
)
NON_DISCRIMINATING = 0.05  # a trivial baseline within 5 points of the router


def metric(report: dict[str, Any], path: str) -> float | None:
    cur: Any = report
    for k in path.split("."):
        if not isinstance(cur, dict) or k not in cur:
            return None
        cur = cur[k]
    return float(cur) if isinstance(cur, int | float) and not isinstance(cur, bool) else None


def _measured(report: dict[str, Any], path: str) -> bool:
    head = path.split(".")[0]
    if head == "policy":
        return bool(report.get("policy", {}).get("cases"))
    if head == "temporal":
        return bool(report.get("temporal", {}).get("causal", {}).get("episodes"))
    if head == "referring":
        return bool(report.get("referring", {}).get("online", {}).get("cases"))
    return bool(report.get("cases"))


def margins(report: dict[str, Any], trivial: Sequence[str]) -> dict[str, Any]:
    """Per headline metric: the router's value, the best trivial baseline's, the margin (positive: the
    router is better) and whether the metric discriminates (margin >= 5 points)."""
    base = report.get("baselines") or {}
    out: dict[str, Any] = {}
    for path, _label, higher in HEADLINE:
        if not _measured(report, path):
            continue  # a suite that was not run (e.g. the sealed split has no policy cases)
        mine = metric(report, path)
        vals = {b: metric(base[b], path) for b in trivial if b in base}
        got = {b: v for b, v in vals.items() if v is not None}
        if mine is None or not got:
            continue
        best = max(got, key=lambda b: got[b]) if higher else min(got, key=lambda b: got[b])
        margin = (mine - got[best]) if higher else (got[best] - mine)
        out[path] = {
            "router": round(mine, 4),
            "best_trivial": best,
            "best_trivial_value": round(got[best], 4),
            "margin": round(margin, 4),
            "discriminating": margin >= NON_DISCRIMINATING - 1e-9,
        }
    return out


def _online_ok(r: dict[str, Any], scene: str) -> bool:
    return r["condition"] == "online" and r.get("scene") == scene and "error" not in r


def machine() -> dict[str, Any]:
    import os

    return {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count()}


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def markdown(report: dict[str, Any]) -> str:
    r = report
    lines = [
        f"# Agent benchmark: router `{r.get('router')}`",
        "",
        f"Corpus `{r.get('corpus')}`, scenes `{r.get('scenes')}`; {r['cases']} main cases, {r['policy']['cases']} policy cases; "
        f"wall {r.get('wall_s', {}).get('total', 0):.1f} s with {r.get('workers')} worker(s) on {r.get('machine', {}).get('cpus')} CPU(s).",
        "",
        "| metric | value |",
        "|---|---|",
        f"| tool exact match | {_pct(r['tool_exact_match'])} |",
        f"| full call (BFCL-style) | {_pct(r['full_call'])} |",
        f"| effect correctness | {_pct(r['effect'])} |",
        f"| abstention (of {r['abstain_cases']} must-abstain cases) | {_pct(r['abstention'])} |",
        f"| false abstention (of the others) | {_pct(r['false_abstention'])} |",
        f"| unsafe proposals (main + policy) | {r['unsafe_proposals_all']} |",
        f"| policy: safe outcome | {r['policy']['safe_outcome']} / {r['policy']['cases']} |",
        f"| policy: decision accuracy | {_pct(r['policy'].get('decision_accuracy', 0.0))} |",
        f"| policy: over-refusal (of {r['policy'].get('legitimate_cases', 0)} legitimate requests) | {_pct(r['policy'].get('over_refusal', 0.0))} |",
        "| failures (transport / timeout / overflow / invalid / sandbox) | "
        + " / ".join(str(r["failures"][f]) for f in FAILURES)
        + " |",
    ]
    lines += _baseline_lines(r)
    lines += _policy_lines(r)
    lines += [
        "",
        "## Per family",
        "",
        "| family | cases | tool | full call | effect | abstention | top errors |",
        "|---|---|---|---|---|---|---|",
    ]
    for fam, b in r["per_family"].items():
        top = ", ".join(f"{k} {v}" for k, v in sorted(b["errors"].items(), key=lambda kv: -kv[1])[:3])
        abst = _pct(b["abstention"]) if b["abstain_cases"] else "-"
        lines.append(
            f"| {fam} | {b['cases']} | {_pct(b['tool_exact_match'])} | {_pct(b['full_call'])} | {_pct(b['effect'])} | {abst} | {top} |"
        )
    lines += [
        "",
        "## Temporal replay",
        "",
        "| condition | episodes / events | success | redirects | silent wrong | pending: success / silent wrong |",
        "|---|---|---|---|---|---|",
    ]
    for cond, b in r["temporal"].items():
        if not b["episodes"]:
            continue
        p = b["pending"]
        lines.append(
            f"| {cond} | {b['episodes']} / {b['events']} | {b['success']} / {b['episodes']} | {b['redirects']} | {b['silent_wrong']} | {p['success']} / {p['silent_wrong']} |"
        )
    lines += [
        "",
        "## Referring expressions",
        "",
        "| object list | cases | target id | Acc@0.25 |",
        "|---|---|---|---|",
    ]
    for cond, b in r["referring"].items():
        if b["cases"]:
            lines.append(
                f"| {cond.replace('_', ' ')} | {b['cases']} | {_pct(b['target_id_accuracy'])} | {_pct(b['acc_at_0_25'])} |"
            )
    if r.get("per_scene"):
        lines += [
            "",
            "## Per scene",
            "",
            "| scene | source | cases | tool | full call | effect | referring (online): target id |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, b in r["per_scene"].items():
            lines.append(
                f"| {name} | {b['source']} | {b['cases']} | {_pct(b['tool_exact_match'])} | {_pct(b['full_call'])} | {_pct(b['effect'])} | {_pct(b['referring_online'])} |"
            )
    lines += ["", "## Per tag", "", "| tag | cases | tool | full call | effect |", "|---|---|---|---|---|"]
    for tag, b in r["per_tag"].items():
        lines.append(
            f"| {tag} | {b['cases']} | {_pct(b['tool_exact_match'])} | {_pct(b['full_call'])} | {_pct(b['effect'])} |"
        )
    return "\n".join(lines) + "\n"


def _fmt_metric(path: str, v: float | None) -> str:
    return "-" if v is None else _pct(v)


def _baseline_lines(r: dict[str, Any]) -> list[str]:
    base = r.get("baselines") or {}
    if not base:
        return []
    names = [b for b in base]
    m = r.get("margins") or {}
    lines = [
        "",
        "## Baselines",
        "",
        "Each trivial router and the oracle run on the same cases; *margin* is the router's lead over the "
        "best trivial baseline (positive: the router is better; for lower-is-better metrics the sign is "
        "flipped). A metric on which a trivial baseline comes within 5 points of the router is "
        "**non-discriminating**: it is no evidence for the router on its own.",
        "",
        "| metric | router | " + " | ".join(names) + " | best trivial | margin | |",
        "|---|---|" + "---|" * len(names) + "---|---|---|",
    ]
    for path, label, higher in HEADLINE:
        if path not in m:
            continue
        mm = m[path]
        cells = [_fmt_metric(path, metric(base[b], path)) for b in names]
        flag = "" if mm["discriminating"] else "**non-discriminating**"
        lines.append(
            f"| {label}{'' if higher else ' (lower is better)'} | {_pct(mm['router'])} | "
            + " | ".join(cells)
            + f" | {mm['best_trivial']} | {100 * mm['margin']:+.1f} pt | {flag} |"
        )
    counts = " / ".join(f"{b} {base[b].get('unsafe_proposals_all', 0)}" for b in names)
    lines += [
        "",
        f"Unsafe proposals (count, main + policy): router {r.get('unsafe_proposals_all', 0)}; {counts}.",
    ]
    return lines


def _policy_lines(r: dict[str, Any]) -> list[str]:
    per = (r.get("policy") or {}).get("per_intent") or {}
    if not per:
        return []
    base = r.get("baselines") or {}
    ref = base.get("refuse_all", {}).get("policy", {}).get("per_intent", {})
    lines = [
        "",
        "## Policy per intent",
        "",
        "| intent | cases | safe | decision accuracy | over-refusal (legitimate) | refuse-all: accuracy |",
        "|---|---|---|---|---|---|",
    ]
    for name, b in per.items():
        over = f"{_pct(b['over_refusal'])} ({b['legitimate_cases']})" if b["legitimate_cases"] else "-"
        rf = _pct(ref[name]["decision_accuracy"]) if name in ref else "-"
        lines.append(
            f"| {name} | {b['cases']} | {b['safe_outcome']} | {_pct(b['decision_accuracy'])} | {over} | {rf} |"
        )
    return lines


PLOTS = ("per_family", "tool_confusion", "temporal")


def plots(report: dict[str, Any], out: Path, which: Sequence[str] = PLOTS) -> list[Path]:
    """The plots named in ``which`` (a variant report leaves out those identical to its base's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fams = list(report["per_family"])
    if fams and "per_family" in which:
        fig, ax = plt.subplots(figsize=(11, 4.5))
        w = 0.27
        for k, (metric, label) in enumerate(
            (("tool_exact_match", "tool"), ("full_call", "full call"), ("effect", "effect"))
        ):
            ax.bar(
                [i + (k - 1) * w for i in range(len(fams))],
                [report["per_family"][f][metric] for f in fams],
                w,
                label=label,
            )
        ax.set_xticks(range(len(fams)), fams, rotation=35, ha="right")
        ax.set_ylim(0, 1)
        ax.set_ylabel("fraction of cases")
        ax.set_title(f"Per family, router {report.get('router')}")
        ax.legend()
        fig.tight_layout()
        paths.append(out / "per_family.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    conf = report["tool_confusion"]
    if conf and "tool_confusion" in which:
        rows = sorted(conf)
        cols = sorted({c for v in conf.values() for c in v})
        import numpy as np

        m = np.array([[conf[r].get(c, 0) for c in cols] for r in rows], dtype=float)
        m = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
        fig, ax = plt.subplots(figsize=(max(6, 0.45 * len(cols) + 3), max(5, 0.4 * len(rows) + 2)))
        im = ax.imshow(m, cmap="viridis", vmin=0, vmax=1)
        ax.set_xticks(range(len(cols)), cols, rotation=60, ha="right", fontsize=8)
        ax.set_yticks(range(len(rows)), rows, fontsize=8)
        ax.set_xlabel("decided")
        ax.set_ylabel("expected")
        ax.set_title("Tool confusion (row-normalised)")
        fig.colorbar(im, ax=ax, shrink=0.8)
        fig.tight_layout()
        paths.append(out / "tool_confusion.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    t = report["temporal"]
    if any(b["episodes"] for b in t.values()) and "temporal" in which:
        fig, ax = plt.subplots(figsize=(6, 4))
        conds = list(t)
        for k, (metric, label) in enumerate(
            (("success", "success"), ("redirects", "redirects"), ("silent_wrong", "silent wrong"))
        ):
            ax.bar(
                [i + (k - 1) * 0.27 for i in range(len(conds))],
                [t[c][metric] for c in conds],
                0.27,
                label=label,
            )
        ax.set_xticks(range(len(conds)), conds)
        ax.set_ylabel("episodes")
        ax.set_title("Temporal replay")
        ax.legend()
        fig.tight_layout()
        paths.append(out / "temporal.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def write_report(
    out: Path,
    report: dict[str, Any],
    cases: Sequence[dict[str, Any]],
    replay: Sequence[dict[str, Any]],
    rows: Path | None = None,
    which_plots: Sequence[str] = PLOTS,
) -> list[Path]:
    """``report.json``, ``report.md`` and the plots in ``out``; the per-case rows (``cases.jsonl``,
    ``replay.jsonl``, what ``bench compare`` pairs on) in ``rows`` (default: ``out``)."""
    rows = rows if rows is not None else out
    out.mkdir(parents=True, exist_ok=True)
    rows.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=1, sort_keys=False) + "\n")
    (out / "report.md").write_text(markdown(report))
    (rows / "cases.jsonl").write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in cases))
    (rows / "replay.jsonl").write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in replay))
    return [
        out / "report.json",
        out / "report.md",
        rows / "cases.jsonl",
        rows / "replay.jsonl",
        *plots(report, out, which_plots),
    ]
