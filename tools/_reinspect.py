"""Reinspect missions' before / after: the object's per-object quality (the Scene Model's
``quality.psnr_db``, ``quality.views``, ``coverage``, computed by the mapper) when the mission
starts, and again in the first Scene Model version that fused views taken after the robot arrived.

"Fused views taken after it arrived" is read from the Scene Model alone: a version newer than the
one current at arrival whose object has a newer ``quality.last_observed`` (or a different view
count) than at the start. Nothing is retried: a mission that ends other than ``arrived`` reports
``mission_failed`` with the mission's cause; no such version within ``wait_s`` of arrival reports
``not_remeasured`` (the views were taken but the map did not show them: our stack's).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from scene_model import SceneObject

from ._results import MissionInfo, ReinspectReport, ReinspectTarget
from ._view import SceneView

Lookup = Callable[[SceneView, int], SceneObject | None]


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
                p.report = p.report.model_copy(update={"arrived_at": now})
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
        )
        self._pending[info.mission_id] = p
        if len(self._pending) > self._keep:  # forget the oldest finished reports
            for mid in [m for m, q in self._pending.items() if q.report.outcome != "awaiting_views"][
                : len(self._pending) - self._keep
            ]:
                del self._pending[mid]
        return p

    def _measure(self, p: _Pending, view: SceneView, now: float) -> None:
        assert p.arrived_version is not None
        targets = []
        for t in p.report.targets:
            if t.version_after is not None:
                targets.append(t)
                continue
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
                targets.append(t)
                continue
            after = o.quality.psnr_db
            gain = None if after is None or t.psnr_before_db is None else after - t.psnr_before_db
            rose = None if after is None else (t.psnr_before_db is None or after > t.psnr_before_db)
            targets.append(
                t.model_copy(
                    update={
                        "psnr_after_db": after,
                        "coverage_after": o.coverage,
                        "views_after": o.quality.views,
                        "version_after": view.version,
                        "gain_db": gain,
                        "rose": rose,
                    }
                )
            )
        upd: dict[str, object] = {"targets": targets}
        if all(t.version_after is not None for t in targets):
            upd["outcome"] = "measured"
        elif p.report.arrived_at is not None and now - p.report.arrived_at > self.wait_s:
            upd["outcome"], upd["cause"] = "not_remeasured", "map_unchanged"
        p.report = p.report.model_copy(update=upd)
