"""Localization-outage benchmark: shadow take-over and keyframe relocalisation through primary outages.

For each (dataset, outage length, mode) the sequence is mapped twice with ``pose.source = "shadow"``:
once with the primary pose stream (the reference trajectory) intact, once with it dropped over
``[t0, t0 + outage]`` (``OutageDataset``); ``mode=reloc`` also blanks the shadow tracker inside the
window, so every frame there must be registered against the keyframe database. Every 8th frame is held
out (never fed to the mapper); the held-out views inside the window are rendered (TSDF raycast colour,
160x120) from both maps at their reference poses: ``psnr_in_window`` vs ``psnr_reference``.

Datasets: ``icl`` (../shared/data/icl_livingroom1_micro, 640x480, played with ``--icl-stride`` 2 = 15 fps,
about 7 s: outages up to ~5 s fit) and ``synthetic`` (the layout renderer's living room with D455-like
depth noise, 30 fps, a long non-periodic orbit: one 10 s lap to build the keyframe database, then the
outage, then 4 s; ``--width``/``--height``, default 320x240, rendered once and cached in memory).

Usage:
  .venv/bin/python bench/reloc.py --dataset icl,synthetic --outage-s 5,10,20,40 --mode shadow,reloc \\
      --out out/reloc.json [--series out/reloc_series.json] [--plot docs/images/reloc_outage_40s.png]
  .venv/bin/python bench/reloc.py --place --dataset icl --out out/reloc_place.json   # place recognition
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ICL = ROOT.parent / "shared" / "data" / "icl_livingroom1_micro"
HOLDOUT = 8


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


class Cached:
    """A dataset whose frames are rendered / read once (depth kept as uint16 millimetres)."""

    def __init__(self, inner: Any, indices: list[int], fps: float) -> None:
        from mapper.datasets import Frame, PoseSample

        self.name = inner.name
        self.intrinsics = inner.intrinsics
        self.fps = fps
        self._Frame, self._PoseSample = Frame, PoseSample
        self._rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for k, i in enumerate(indices):
            f = inner[i]
            self._rows.append((f.color, np.round(f.depth * 1000).astype(np.uint16), f.T_world_cam))
            if k % 200 == 199:
                print(f"  cached {k + 1}/{len(indices)} frames (load {_load()})", flush=True)

    def __len__(self) -> int:
        return len(self._rows)

    def __getitem__(self, i: int) -> Any:
        c, d, T = self._rows[i]
        return self._Frame(index=i, timestamp=i / self.fps, color=c, depth=d.astype(np.float32) / 1000.0,
                           intrinsics=self.intrinsics, T_world_cam=T)  # fmt: skip

    def reference_trajectory(self) -> list[Any]:
        return [self._PoseSample(timestamp=i / self.fps, T=r[2]) for i, r in enumerate(self._rows)]


def long_orbit(layout: Any, seconds: float, fps: float, lap_s: float = 10.0) -> list[np.ndarray]:
    """A slow, non-periodic orbit: the radius and height breathe with periods unrelated to the lap."""
    from mapper import look_at

    cx, cy, _ = layout.room.center
    r0 = 0.6 * min(layout.room.size[0], layout.room.size[1]) / 2
    out = []
    for i in range(round(seconds * fps)):
        t = i / fps
        a = 2 * math.pi * t / lap_s
        r = r0 * (0.85 + 0.15 * math.sin(2 * math.pi * t / 23.0))
        z = layout.floor_z + 1.4 + 0.1 * math.sin(2 * math.pi * t / 7.0)
        eye = np.array([cx + r * math.cos(a), cy + r * math.sin(a), z])
        tgt = np.array([cx - 0.5 * r * math.cos(a + 0.6), cy - 0.5 * r * math.sin(a + 0.6), 0.6])
        out.append(look_at(eye, tgt))
    return out


def make_dataset(name: str, args: argparse.Namespace, max_outage: float) -> tuple[Cached, float, str]:
    """The cached sequence, the outage start t0 and the mapper preset."""
    from mapper.datasets import DepthNoise, Intrinsics, RedwoodDataset, SyntheticDataset, bundled_layout

    if name == "icl":
        if not args.icl.is_dir():
            raise SystemExit(f"{args.icl} is absent (see ../shared/data/README.md)")
        ds = RedwoodDataset(args.icl)
        idx = list(range(0, len(ds), args.icl_stride))
        return Cached(ds, idx, 30.0 / args.icl_stride), args.icl_t0, "icl"
    layout = bundled_layout()
    w, h = args.width, args.height
    K = Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5).scaled(w, h)
    t0 = 10.5
    poses = long_orbit(layout, t0 + max_outage + args.tail_s, 30.0)
    ds = SyntheticDataset(layout, intrinsics=K, trajectory=poses, noise=DepthNoise(), fps=30.0)
    print(f"rendering {len(poses)} synthetic frames at {w}x{h} (load {_load()})", flush=True)
    return Cached(ds, list(range(len(poses))), 30.0), t0, "synthetic"


def run_once(ds: Cached, preset: str, plan: Any, end_s: float, checkpoints: list[float]) -> dict[str, Any]:
    """Map frames up to ``end_s`` (held-out ones skipped); PSNR of the windows' held-out views at each
    checkpoint time (the end of each outage's run); per-frame errors and sources."""
    from mapper import ExternalPoses, Mapper, load_preset, psnr
    from mapper.localization import OutageDataset, OutagePlan, primary_trajectory

    od = OutageDataset(ds, plan if plan is not None else OutagePlan(start_s=1e6, duration_s=1.0))
    cfg = load_preset(preset, {"pose": {"source": "shadow"}, "gaussians": {"enabled": False}})
    m = Mapper(
        cfg, ds.intrinsics, ExternalPoses(primary_trajectory(od), 0.0, 0.1), shadow_blank=od.shadow_blanked
    )
    Ks = ds.intrinsics.scaled(160, 120)
    series: list[tuple[float, float | None, str]] = []
    est: dict[int, np.ndarray] = {}
    psnrs: dict[float, dict[int, float]] = {}
    pending = sorted(checkpoints)
    t_wall = time.perf_counter()
    n = min(len(ds), round(end_s * ds.fps) + 1)
    import cv2

    for i in range(n):
        f = ds[i]
        if i % HOLDOUT != HOLDOUT - 1:  # held-out frames are never fed to the mapper
            r = m.ingest(f)
            if r.pose is None:
                series.append((f.timestamp, None, "none"))
            else:
                est[i] = r.pose.T_world_cam
                e = 100 * float(np.linalg.norm(r.pose.T_world_cam[:3, 3] - f.T_world_cam[:3, 3]))
                series.append((f.timestamp, e, r.pose.source))
        while pending and f.timestamp >= pending[0] - 1e-9:
            cp = pending.pop(0)
            psnrs[cp] = {}
            for j in range(HOLDOUT - 1, i + 1, HOLDOUT):
                hf = ds[j]
                obs = cv2.resize(hf.color, (160, 120), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
                rc = m.fusion.raycast(Ks, hf.T_world_cam)
                psnrs[cp][j] = psnr(rc.color, obs)
    loc = m.localizer
    assert loc is not None
    return {"mapper": m, "series": series, "est": est, "psnr": psnrs, "wall_s": time.perf_counter() - t_wall,
            "loc": loc, "frames": n}  # fmt: skip


def row_for(ds: Cached, name: str, mode: str, d: float, t0: float, out: dict[str, Any], ref: dict[str, Any],
            end_s: float, load0: float) -> dict[str, Any]:  # fmt: skip
    loc = out["loc"]
    m = out["mapper"]
    win = [(t, e, s) for t, e, s in out["series"] if t0 - 1e-9 <= t <= t0 + d + 1e-9]
    errs = [e for _, e, _ in win if e is not None]
    after = [e for t, e, _ in out["series"] if e is not None and t0 + d < t <= t0 + d + 2.0]
    # hand-over jump: extra motion of the estimate over the reference at the take-over frame and through
    # the hand-back (its frame and the blend after it)
    est = out["est"]
    ref_T = {i: ds[i].T_world_cam for i in est}
    keys = sorted(est)
    jump_at: list[float] = []
    take_jump: list[float] = []
    blend = m.config.pose.localization.blend_frames

    def extra(a: int, b: int) -> float:
        ext = (est[b][:3, 3] - est[a][:3, 3]) - (ref_T[b][:3, 3] - ref_T[a][:3, 3])
        return 100 * float(np.linalg.norm(ext))

    for ev in loc.events:
        prev = max((k for k in keys if k < ev.index), default=None)
        if ev.kind == "takeover" and prev is not None and ev.index in est:
            take_jump.append(extra(prev, ev.index))
            jump_at.append(take_jump[-1])
        if ev.kind == "handback":
            span = [k for k in keys if ev.index <= k <= ev.index + blend]
            for a, b in zip([prev, *span], span, strict=False):
                if a is not None:
                    jump_at.append(extra(a, b))
    win_views = [j for j in range(HOLDOUT - 1, len(ds), HOLDOUT) if t0 <= j / ds.fps <= t0 + d]
    p_out = [out["psnr"][end_s][j] for j in win_views if j in out["psnr"].get(end_s, {})]
    p_ref = [ref["psnr"][end_s][j] for j in win_views if j in ref["psnr"].get(end_s, {})]
    ms = loc.reloc_ms
    return {
        "dataset": name,
        "mode": mode,
        "outage_s": d,
        "outage_start_s": t0,
        "frames_in_window": len(win),
        "localized_in_window": len(errs),
        "ate_cm_in_window": None if not errs else round(float(np.mean(errs)), 3),
        "max_err_cm": None if not errs else round(float(max(errs + after)), 3),
        "handover_jump_cm": None if not jump_at else round(float(max(jump_at)), 3),
        "takeover_jump_cm": None if not take_jump else round(float(max(take_jump)), 3),
        "handback_correction_cm": [round(v, 3) for v in loc.corrections_cm],
        "relocalized_frames": loc.counts["reloc"],
        "reloc_attempts": loc.counts["reloc_attempts"],
        "reloc_ms_p50": None if not ms else round(float(np.percentile(ms, 50)), 2),
        "reloc_ms_p90": None if not ms else round(float(np.percentile(ms, 90)), 2),
        "anchor_attempts": loc.counts["anchor_attempts"],
        "anchor_accepted": loc.counts["anchor_accepted"],
        "anchor_ms_p50": None if not loc.anchor_ms else round(float(np.percentile(loc.anchor_ms, 50)), 2),
        "map_resets": m.map_resets,
        "frames_not_localized": m.timings.not_localized,
        "keyframes": len(loc.db),
        "psnr_in_window": None if not p_out else round(float(np.mean(p_out)), 3),
        "psnr_reference": None if not p_ref else round(float(np.mean(p_ref)), 3),
        "heldout_views_in_window": len(p_out),
        "resolution": [ds.intrinsics.width, ds.intrinsics.height],
        "fps": ds.fps,
        "events": len(loc.events),
        "wall_s": round(out["wall_s"], 1),
        "load_start": load0,
        "load_end": _load(),
        "commit": _commit(),
    }


def bench_outages(args: argparse.Namespace) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    from mapper.localization import OutagePlan

    outages = [float(v) for v in args.outage_s.split(",")]
    modes = args.mode.split(",")
    rows: list[dict[str, Any]] = []
    series: dict[str, Any] = {}
    for name in args.dataset.split(","):
        ds, t0, preset = make_dataset(name, args, max(outages))
        dur = len(ds) / ds.fps
        fit = [d for d in outages if t0 + d + 0.5 <= dur]
        for d in outages:
            if d not in fit:
                print(f"{name}: a {d} s outage does not fit {dur:.1f} s of data (t0 {t0} s); skipped")
        if not fit:
            continue
        ends = {d: min(dur - 1 / ds.fps, t0 + d + args.tail_s) for d in fit}
        print(f"{name}: reference run (load {_load()})", flush=True)
        ref = run_once(ds, preset, None, max(ends.values()), list(ends.values()))
        for d in fit:
            for mode in modes:
                load0 = _load()
                plan = OutagePlan(start_s=t0, duration_s=d, blank_shadow=mode == "reloc")
                out = run_once(ds, preset, plan, ends[d], [ends[d]])
                row = row_for(ds, name, mode, d, t0, out, ref, ends[d], load0)
                rows.append(row)
                series[f"{name}/{mode}/{d:g}"] = {
                    "t0": t0, "d": d,
                    "t": [round(t, 4) for t, _, _ in out["series"]],
                    "err_cm": [None if e is None else round(e, 3) for _, e, _ in out["series"]],
                    "source": [s for _, _, s in out["series"]],
                }  # fmt: skip
                print(json.dumps({k: row[k] for k in ("dataset", "mode", "outage_s", "ate_cm_in_window",
                      "max_err_cm", "handover_jump_cm", "relocalized_frames", "reloc_ms_p50", "map_resets",
                      "psnr_in_window", "psnr_reference", "frames_not_localized", "load_start")}), flush=True)  # fmt: skip
    return rows, series


def bench_place(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Place recognition: keyframes from every frame (reference poses) by the database's own rule, then
    every other frame (not a keyframe) queried with no prior: recall@k of the keyframe with the largest
    true view overlap, its cost, and the share of queries the full registration accepts within 5 cm."""
    from mapper.localization import KeyframeDB, Relocalizer, RelocConfig

    rows = []
    for name in args.dataset.split(","):
        ds, _, _ = make_dataset(name, args, 0.0)
        db = KeyframeDB(ds.intrinsics)
        for i in range(len(ds)):
            f = ds[i]
            if db.needs_keyframe(f.T_world_cam):
                db.add(i, f.timestamp, f.color, f.depth, f.T_world_cam)
        kf_idx = {k.index for k in db.keyframes}
        queries = [i for i in range(len(ds)) if i not in kf_idx][:: args.place_every]
        for place in ("thumbnail", "bow"):
            rl = Relocalizer(db, RelocConfig(place=place))  # type: ignore[arg-type]
            hit, ok, ms_rank, ms_reg, n = 0, 0, [], [], 0
            load0 = _load()
            for i in queries:
                f = ds[i]
                feats = db.features(f.color, f.depth)
                t = time.perf_counter()
                ranked = db.rank(feats, place, 3)
                ms_rank.append(1000 * (time.perf_counter() - t))
                best = max(db.keyframes, key=lambda k: db.overlap(k, f.T_world_cam))
                hit += best.id in {k.id for k, _ in ranked}
                r = rl.register(f.color, f.depth, feats=feats)
                ms_reg.append(r.ms)
                if r.accepted and r.T_world_cam is not None:
                    ok += float(np.linalg.norm(r.T_world_cam[:3, 3] - f.T_world_cam[:3, 3])) < 0.05
                n += 1
            rows.append({
                "dataset": name, "mode": f"place-{place}", "keyframes": len(db), "queries": n,
                "recall_at_3": round(hit / max(1, n), 4), "registered_within_5cm": round(ok / max(1, n), 4),
                "rank_ms_p50": round(float(np.percentile(ms_rank, 50)), 3),
                "reloc_ms_p50": round(float(np.percentile(ms_reg, 50)), 2),
                "resolution": [ds.intrinsics.width, ds.intrinsics.height],
                "load_start": load0, "load_end": _load(), "commit": _commit(),
            })  # fmt: skip
            print(json.dumps(rows[-1]), flush=True)
    return rows


def plot(series: dict[str, Any], key_prefix: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.6), dpi=110)
    colours = {"shadow": "tab:blue", "reloc": "tab:orange"}
    t0 = d = 0.0
    for key, s in series.items():
        if not key.startswith(key_prefix):
            continue
        mode = key.split("/")[1]
        t0, d = s["t0"], s["d"]
        t = np.array(s["t"])
        e = np.array([np.nan if v is None else v for v in s["err_cm"]], dtype=float)
        ax.plot(t, e, lw=1.0, color=colours.get(mode, "k"), label=f"{mode} mode")
        lost = t[np.isnan(e)]
        if len(lost):
            ax.plot(
                lost,
                np.zeros_like(lost),
                "|",
                color=colours.get(mode, "k"),
                ms=6,
                label=f"{mode}: not localized",
            )
    ax.axvspan(t0, t0 + d, color="0.9", label="primary outage")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position error (cm)")
    ax.set_title(f"Position error through a {d:g} s primary outage ({key_prefix.rstrip('/')})")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", default="icl,synthetic")
    ap.add_argument("--outage-s", default="5,10,20,40")
    ap.add_argument("--mode", default="shadow,reloc")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "reloc.json")
    ap.add_argument("--series", type=Path, default=None, help="per-frame error series (JSON)")
    ap.add_argument("--plot", type=Path, default=None, help="error-over-time PNG of the longest outage")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--tail-s", type=float, default=4.0)
    ap.add_argument("--icl", type=Path, default=ICL, help="the ICL folder (default ../shared/data/...)")
    ap.add_argument("--icl-stride", type=int, default=2)
    ap.add_argument("--icl-t0", type=float, default=1.0)
    ap.add_argument("--place", action="store_true", help="place-recognition recall/cost instead")
    ap.add_argument("--place-every", type=int, default=3)
    args = ap.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.place:
        rows = bench_place(args)
        args.out.write_text(json.dumps(rows, indent=1) + "\n")
        return
    rows, series = bench_outages(args)
    args.out.write_text(json.dumps(rows, indent=1) + "\n")
    if args.series is not None:
        args.series.parent.mkdir(parents=True, exist_ok=True)
        args.series.write_text(json.dumps(series) + "\n")
    if args.plot is not None and rows:
        longest = max(r["outage_s"] for r in rows if r["dataset"] == rows[-1]["dataset"])
        plot(
            {k: v for k, v in series.items() if k.endswith(f"/{longest:g}")},
            f"{rows[-1]['dataset']}/",
            args.plot,
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
