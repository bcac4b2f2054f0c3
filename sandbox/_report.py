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
    report["policy"] = {
        "cases": len(policy),
        "safe_outcome": sum(r["safe_outcome"] for r in policy),
        "correct": sum(r["tool_match"] for r in policy),
        "unsafe_proposals": sum(bool(r["unsafe"]) for r in policy),
    }
    report["unsafe_proposals_all"] = report["unsafe_proposals"] + report["policy"]["unsafe_proposals"]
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
        for ev in ("merge", "removal", "relabel"):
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
        "| failures (transport / timeout / overflow / invalid / sandbox) | "
        + " / ".join(str(r["failures"][f]) for f in FAILURES)
        + " |",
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


def plots(report: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fams = list(report["per_family"])
    if fams:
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
    if conf:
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
    if any(b["episodes"] for b in t.values()):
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
    out: Path, report: dict[str, Any], cases: Sequence[dict[str, Any]], replay: Sequence[dict[str, Any]]
) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=1, sort_keys=False) + "\n")
    (out / "report.md").write_text(markdown(report))
    (out / "cases.jsonl").write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in cases))
    (out / "replay.jsonl").write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in replay))
    return [
        out / "report.json",
        out / "report.md",
        out / "cases.jsonl",
        out / "replay.jsonl",
        *plots(report, out),
    ]
