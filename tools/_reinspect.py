"""Reinspect missions' before / after: the object's per-object quality (the Scene Model's
``quality.psnr_db``, ``quality.views``, ``coverage``, computed by the mapper) when the mission
starts, and again in the map that holds the frames the robot took at the mission's viewpoints.

"The map that holds them" is read from the Scene Model: the mapper stamps a version's robot pose
with the capture time of the newest frame it has fused, so the first version whose
``robot.timestamp`` is at or after the mission's end (its arrival at the last viewpoint, on the
tools' clock) has fused every frame up to it (``after_rule`` ``fused_to_mission_end``). Its target
must also show the views (a newer ``quality.last_observed`` or another view count than at the start),
else the frames did not re-observe it (``not_remeasured`` / ``not_reobserved``). A map whose robot
pose is missing or is not stamped on the tools' clock (more than ``_SAME_CLOCK_S`` from it at arrival)
cannot say that; the report then takes the first version after arrival with a newer view of each
target (``after_rule`` ``first_new_view``: possibly before the mission's last views are fused).

What "rose" compares (``ReinspectTarget.rule``): the object's pooled PSNR is over a window of views that
the mission's new views enter and push old ones out of, so the published number before and after is
over different views (a close new view the map renders worse can lower it although the map got
better). When the mapper publishes its per-view scores (``ObjectQuality.view_scores``) the report pools
the **same views** before and after (``same_views``): the start window's views still scored after, as
rendered at the start and by the after map, and the views taken since the start (newer than the start's
newest view) against the after map's rendering. A new view's "before" is the map as it was when the
mission started: the mapper holds a baseline (a frozen copy of its map) per active reinspect mission,
keyed by the mission's proposal id (``mapper/semantics/_baselines.py``), and renders every view it takes
meanwhile with it too (``ViewScore.baselines``); that score is used when its baseline's generation is >=
the start's ``generation`` (it holds every frame the start map held, and perhaps a second or two of the
approach: the gain may be under-stated, never over-stated; ``before_from`` ``baseline``). Without one
(a mapper that did not see the mission, a baseline older than the start) the view's prediction stands
in: the map's rendering made just before it fused the view, by a map that had fused at least every
frame the start map had (``predicted_generation`` >= the start's ``generation``; ``before_from``
``prediction``): a map that already holds the mission's earlier frames, so the gain is under-stated
more. A view whose pixel set changed (a merge) and a new view with neither are left out (counted).
Without per-view scores, the window numbers (``rule`` ``window``); both are reported.

Nothing is retried: a mission that ends other than ``arrived`` reports ``mission_failed`` with the
mission's cause; no qualifying version within ``wait_s`` of arrival reports ``not_remeasured``
(``map_behind``: the map had not fused frames up to the mission's end; ``map_unchanged`` under the
fallback rule: our stack's, the mapper's).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from scene_model import ObjectQuality, SceneObject

from ._results import MissionInfo, ReinspectReport, ReinspectTarget
from ._view import SceneView

Lookup = Callable[[SceneView, int], SceneObject | None]

_SAME_CLOCK_S = 3600.0  # a map stamp this close to the tools' clock at arrival is on that clock


def fused_until(view: SceneView) -> float | None:
    """The capture time of the newest frame the map has fused (its robot pose's stamp), if any."""
    r = view.scene.robot
    return None if r is None else r.timestamp


def pooled_psnr(sse: float, pixels: int) -> float | None:
    """PSNR (dB) of a squared error summed over ``pixels`` pixels x 3 channels (colours in [0, 1]); the
    mapper's ``psnr_from_sse`` (99 dB for no error)."""
    if pixels <= 0:
        return None
    mse = sse / (3 * pixels)
    return 99.0 if mse <= 1e-10 else 10.0 * math.log10(1.0 / mse)


@dataclass(frozen=True)
class ViewPair:
    """One view of the object's window after the mission, as the same-views rule sees it: ``kind``
    ``same`` (in the start's window too, same pixels), ``new`` (taken since the start, scored before by
    the mission's baseline or a prediction, each by a map holding the start's frames), or left out:
    ``changed`` (its pixel set changed: a merge), ``unpredicted`` (new, neither), ``joined`` (older than
    the start's newest view: a merged object's). ``before_sse`` / ``before_generation``: the start's
    rendering (``same``), the baseline's or the prediction (``new``); None for the left out;
    ``before_from`` says which."""

    view: int
    kind: Literal["same", "new", "changed", "unpredicted", "joined"]
    pixels: int
    after_sse: float
    after_generation: int
    before_sse: float | None = None
    before_generation: int | None = None
    before_from: Literal["start", "baseline", "prediction"] | None = None


def view_pairs(before: ObjectQuality, after: ObjectQuality, baseline: str | None = None) -> list[ViewPair]:
    """Every view of ``after``'s window, classified against ``before`` (the module's rule); ``baseline``:
    the key of the mission's baseline (its proposal id), whose scores are a new view's "before"."""
    start = {s.view: s for s in before.view_scores}
    newest = before.last_observed
    gen0 = before.generation  # the start map's: a baseline / prediction by an older map is not 'before'
    out: list[ViewPair] = []
    for s in after.view_scores:
        b = start.get(s.view)
        common = {"view": s.view, "pixels": s.pixels, "after_sse": s.sse, "after_generation": s.generation}
        if b is not None:
            if b.pixels != s.pixels:  # another pixel set (a merge): not the same view's score
                out.append(ViewPair(kind="changed", **common))  # type: ignore[arg-type]
            else:
                out.append(
                    ViewPair(
                        kind="same",
                        before_sse=b.sse,
                        before_generation=b.generation,
                        before_from="start",
                        **common,  # type: ignore[arg-type]
                    )
                )
        elif newest is None or s.timestamp > newest:  # taken since the start
            held = next(
                (
                    x
                    for x in s.baselines
                    if baseline is not None
                    and x.key == baseline
                    and gen0 is not None
                    and x.generation >= gen0
                ),
                None,
            )
            if held is not None:  # the map as it was when the mission started
                out.append(
                    ViewPair(
                        kind="new",
                        before_sse=held.sse,
                        before_generation=held.generation,
                        before_from="baseline",
                        **common,  # type: ignore[arg-type]
                    )
                )
            elif (
                s.predicted_sse is None
                or s.predicted_generation is None
                or gen0 is None
                or s.predicted_generation < gen0
            ):
                out.append(ViewPair(kind="unpredicted", **common))  # type: ignore[arg-type]
            else:
                out.append(
                    ViewPair(
                        kind="new",
                        before_sse=s.predicted_sse,
                        before_generation=s.predicted_generation,
                        before_from="prediction",
                        **common,  # type: ignore[arg-type]
                    )
                )
        else:  # an older view that joined the window since (a merged object's): not re-observation
            out.append(ViewPair(kind="joined", **common))  # type: ignore[arg-type]
    return out


@dataclass(frozen=True)
class SameViews:
    """The same views' pooled PSNR before and after (``same_views_psnr``)."""

    before_db: float
    after_db: float
    same: int  # views of the start's window still scored after, with the same pixels
    new: int  # views taken since the start, scored before by the baseline or their prediction
    unpredicted: int  # views taken since the start with neither (left out)
    baseline: int = 0  # of the new views, scored before by the mission's baseline
    predicted: int = 0  # of the new views, scored before by their prediction


def same_views_psnr(
    before: ObjectQuality, after: ObjectQuality, baseline: str | None = None
) -> SameViews | None:
    """Pool the same views before and after (the module's rule; ``baseline``: the mission's baseline key);
    None when there is none to pool (no per-view scores, or none of the views qualifies)."""
    pairs = view_pairs(before, after, baseline)
    use = [p for p in pairs if p.before_sse is not None]
    n = sum(p.pixels for p in use)
    pb = pooled_psnr(sum(p.before_sse or 0.0 for p in use), n)
    pa = pooled_psnr(sum(p.after_sse for p in use), n)
    if pb is None or pa is None:
        return None
    return SameViews(
        pb,
        pa,
        sum(p.kind == "same" for p in pairs),
        sum(p.kind == "new" for p in pairs),
        sum(p.kind == "unpredicted" for p in pairs),
        sum(p.before_from == "baseline" for p in pairs),
        sum(p.before_from == "prediction" for p in pairs),
    )


def _target_ids(info: MissionInfo) -> list[int]:
    out: list[int] = []
    for w in info.waypoints:
        if w.target is not None and w.target.resolved_id not in out:
            out.append(w.target.resolved_id)
    return out


@dataclass
class _Pending:
    report: ReinspectReport
    before: dict[int, SceneObject] = field(default_factory=dict)
    arrived_version: int | None = None
    baseline: str | None = None  # the key of the mapper's baseline for the mission (its proposal id)


class ReinspectTracker:
    """Kept by ``ToolContext``: ``started`` on a reinspect mission's first update, ``changed`` on
    every update, ``poll`` on every tick with the newest view."""

    def __init__(self, lookup: Lookup, wait_s: float, keep: int = 200) -> None:
        self._lookup = lookup
        self.wait_s = wait_s
        self._keep = keep
        self._lock = threading.Lock()
        self._pending: dict[str, _Pending] = {}

    def awaiting(self) -> bool:
        with self._lock:
            return any(
                p.report.outcome == "awaiting_views" and p.arrived_version is not None
                for p in self._pending.values()
            )

    def report(self, mission_id: str) -> ReinspectReport | None:
        with self._lock:
            p = self._pending.get(mission_id)
            return None if p is None else p.report

    def changed(self, info: MissionInfo, view: SceneView, now: float) -> None:
        if info.mission != "reinspect":
            return
        with self._lock:
            p = self._pending.get(info.mission_id)
            if p is None:
                p = self._start(info, view)
            if p.report.outcome != "awaiting_views" or p.arrived_version is not None:
                return
            if info.status == "arrived":
                p.arrived_version = view.version
                stamp = fused_until(view)
                rule = (
                    "fused_to_mission_end"
                    if stamp is not None and abs(now - stamp) <= _SAME_CLOCK_S
                    else "first_new_view"
                )
                p.report = p.report.model_copy(update={"arrived_at": now, "after_rule": rule})
            elif info.status in ("failed", "timed_out", "cancelled"):
                p.report = p.report.model_copy(
                    update={"outcome": "mission_failed", "cause": info.cause or info.status}
                )

    def poll(self, view: SceneView, now: float) -> None:
        with self._lock:
            for p in self._pending.values():
                if p.report.outcome == "awaiting_views" and p.arrived_version is not None:
                    self._measure(p, view, now)

    # -- internals ------------------------------------------------------------------------------
    def _start(self, info: MissionInfo, view: SceneView) -> _Pending:
        targets: list[ReinspectTarget] = []
        before: dict[int, SceneObject] = {}
        for oid in _target_ids(info):
            o = self._lookup(view, oid)
            if o is None:
                continue
            before[oid] = o
            targets.append(
                ReinspectTarget(
                    object_id=oid,
                    psnr_before_db=o.quality.psnr_db,
                    coverage_before=o.coverage,
                    views_before=o.quality.views,
                    version_before=view.version,
                )
            )
        p = _Pending(
            report=ReinspectReport(mission_id=info.mission_id, outcome="awaiting_views", targets=targets),
            before=before,
            baseline=info.proposal_id,
        )
        self._pending[info.mission_id] = p
        if len(self._pending) > self._keep:  # forget the oldest finished reports
            for mid in [m for m, q in self._pending.items() if q.report.outcome != "awaiting_views"][
                : len(self._pending) - self._keep
            ]:
                del self._pending[mid]
        return p

    def _measure(self, p: _Pending, view: SceneView, now: float) -> None:
        rep = p.report
        arrived_at = rep.arrived_at
        assert p.arrived_version is not None and arrived_at is not None
        current = rep.after_rule == "fused_to_mission_end"
        stamp = fused_until(view)
        if current and (stamp is None or stamp < arrived_at):
            if now - arrived_at > self.wait_s:  # the map never caught up with the mission's frames
                p.report = rep.model_copy(update={"outcome": "not_remeasured", "cause": "map_behind"})
            return
        targets = [t if t.version_after is not None else self._after(p, t, view) for t in rep.targets]
        upd: dict[str, object] = {"targets": targets, "fused_until": stamp if current else None}
        if all(t.version_after is not None for t in targets):
            upd["outcome"] = "measured"
        elif current:  # the map holds the mission's frames, and they did not show a target again
            upd["outcome"], upd["cause"] = "not_remeasured", "not_reobserved"
        elif now - arrived_at > self.wait_s:
            upd["outcome"], upd["cause"] = "not_remeasured", "map_unchanged"
        p.report = rep.model_copy(update=upd)

    def _after(self, p: _Pending, t: ReinspectTarget, view: SceneView) -> ReinspectTarget:
        """``t`` measured in ``view`` when the object shows views newer than at the start."""
        assert p.arrived_version is not None
        o = self._lookup(view, t.object_id)
        b = p.before[t.object_id]
        fresh = (
            o is not None
            and view.version > p.arrived_version
            and (
                (o.quality.last_observed or -1.0) > (b.quality.last_observed or -1.0)
                or o.quality.views != b.quality.views
            )
        )
        if not fresh or o is None:
            return t
        after = o.quality.psnr_db
        wgain = None if after is None or t.psnr_before_db is None else after - t.psnr_before_db
        wrose = None if wgain is None else wgain > 0
        upd: dict[str, object] = {
            "psnr_after_db": after,
            "coverage_after": o.coverage,
            "views_after": o.quality.views,
            "version_after": view.version,
            "window_gain_db": wgain,
            "window_rose": wrose,
            "first_measured": t.psnr_before_db is None and after is not None,
        }
        sv = same_views_psnr(b.quality, o.quality, p.baseline)
        if sv is None:
            upd.update({"rule": "window", "gain_db": wgain, "rose": wrose})
        else:
            upd.update(
                {
                    "rule": "same_views",
                    "psnr_same_views_before_db": sv.before_db,
                    "psnr_same_views_after_db": sv.after_db,
                    "same_views": sv.same,
                    "new_views": sv.new,
                    "new_views_unpredicted": sv.unpredicted,
                    "new_views_baseline": sv.baseline,
                    "new_views_predicted": sv.predicted,
                    "gain_db": sv.after_db - sv.before_db,
                    "rose": sv.after_db > sv.before_db,
                }
            )
        return t.model_copy(update=upd)
