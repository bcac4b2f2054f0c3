"""An isolated copy of a scene's state for one case: a SQLite store (a copy of a per-version
template), the tools' ``ToolContext`` with the simulated robot, and the router's confirmation gate.

``SceneBank`` builds one template database per (scene, version) -- the Scene Model versions up to
that one, published through the real store, plus the scene's named places as memory records -- and
hands out either a shared read-only store (for cases that write no memory) or a private copy.
``ReplayStore`` wraps a store for the temporal replay conditions ``frozen`` / ``latest``.
"""

from __future__ import annotations

import os
import shutil
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel

from eval_corpus import EvalScene
from eval_corpus._cases import History
from scene_model import (
    Artifact,
    ArtifactInfo,
    MemoryKind,
    MemoryRecord,
    MemoryRecordIn,
    MergeEvent,
    Resolution,
    ResolveMode,
    SceneModel,
    SceneObject,
    SceneStoreAPI,
    SplitEvent,
    open_store,
)
from tools import ResolvedRef

from ._answer import Answer, answer_of
from ._errors import SandboxRuntimeError
from ._score import Goal, State

_T = TypeVar("_T")
ROBOT_TOOLS = frozenset({"navigate_to", "start_mission"})


def _default_id(model: SceneModel) -> SceneModel:
    return model if model.scene_id == "default" else model.model_copy(update={"scene_id": "default"})


class SceneBank:
    """Template stores per (scene, version), built lazily in ``workdir`` (one per process is fine)."""

    def __init__(
        self,
        scenes: Mapping[str, EvalScene],
        workdir: Path,
        embeddings: bool = False,
        revalidate: bool = True,
    ) -> None:
        self.scenes = dict(scenes)
        self.embeddings = embeddings  # the tools' MiniLM search (slower); fuzzy label matching otherwise
        self.revalidate = revalidate  # False: the gate's re-validation at acceptance off (an ablation)
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self._shared: dict[tuple[str, int], SceneStoreAPI] = {}
        self._lock = threading.Lock()
        self._n = 0

    def template(self, scene: str, version: int) -> Path:
        path = self.workdir / f"template-{scene}-v{version}.db"
        if path.exists():
            return path
        sc = self.scenes[scene]
        tmp = path.with_suffix(".tmp.db")
        tmp.unlink(missing_ok=True)
        store = open_store(f"sqlite:///{tmp}")
        try:
            for m in sc.versions:
                if m.version <= version:
                    store.publish(_default_id(m))
            for place in sc.layout.places:
                store.remember(
                    MemoryRecordIn(
                        kind=MemoryKind.PLACE,
                        text=f"the {place.name}",
                        name=place.name,
                        point=place.point,
                        scene_version=1,
                    )
                )
        finally:
            store.close()
        for suffix in ("-wal", "-shm"):
            Path(str(tmp) + suffix).unlink(missing_ok=True)
        tmp.replace(path)
        return path

    def shared(self, scene: str, version: int) -> SceneStoreAPI:
        with self._lock:
            key = (scene, version)
            if key not in self._shared:
                self._shared[key] = CachedStore(open_store(f"sqlite:///{self.template(scene, version)}"))
            return self._shared[key]

    def private(self, scene: str, version: int) -> tuple[SceneStoreAPI, Path]:
        src = self.template(scene, version)
        with self._lock:
            self._n += 1
            dst = self.workdir / f"case-{os.getpid()}-{self._n}.db"
        shutil.copyfile(src, dst)
        return open_store(f"sqlite:///{dst}"), dst

    def close(self) -> None:
        for s in self._shared.values():
            s.close()
        self._shared.clear()


class CachedStore:
    """A read-only view of a store whose contents do not change (a scene template): every read is
    answered once from SQL and then from memory. Writes are refused, so a case that would write
    (memory) must run on a private copy; the sandbox routes such cases there."""

    def __init__(self, inner: SceneStoreAPI) -> None:
        self.inner = inner
        self.url = inner.url
        self._memo: dict[tuple[Any, ...], Any] = {}

    def _get(self, key: tuple[Any, ...], fn: Callable[[], _T]) -> _T:
        try:
            return self._memo[key]  # type: ignore[no-any-return]
        except KeyError:
            value = fn()
            self._memo[key] = value
            return value

    def publish(self, snapshot: SceneModel) -> int:
        raise SandboxRuntimeError("a cached template store is read-only")

    def put_artifact(
        self,
        version: int,
        kind: str,
        data: bytes,
        content_type: str = "application/octet-stream",
        scene_id: str = "default",
        *,
        keep: int = 2,
    ) -> ArtifactInfo:
        raise SandboxRuntimeError("a cached template store is read-only")

    def get_artifact(
        self, kind: str, version: int | None = None, scene_id: str = "default"
    ) -> Artifact | None:
        return self.inner.get_artifact(kind, version, scene_id)

    def artifact_info(
        self, kind: str, version: int | None = None, scene_id: str = "default"
    ) -> ArtifactInfo | None:
        return self.inner.artifact_info(kind, version, scene_id)

    def latest_version(self, scene_id: str = "default") -> int | None:
        return self._get(("lv", scene_id), lambda: self.inner.latest_version(scene_id))

    def latest(self, scene_id: str = "default") -> SceneModel:
        return self._get(("latest", scene_id), lambda: self.inner.latest(scene_id))

    def at_version(self, version: int, scene_id: str = "default") -> SceneModel:
        return self._get(("at", version, scene_id), lambda: self.inner.at_version(version, scene_id))

    def versions(self, scene_id: str = "default") -> Sequence[int]:
        return self._get(("versions", scene_id), lambda: list(self.inner.versions(scene_id)))

    def get_object(
        self, object_id: int, version: int | None = None, scene_id: str = "default"
    ) -> SceneObject:
        return self._get(
            ("obj", object_id, version, scene_id), lambda: self.inner.get_object(object_id, version, scene_id)
        )

    def object_history(
        self, object_id: int, scene_id: str = "default"
    ) -> Sequence[tuple[int, int | None, SceneObject]]:
        return self._get(
            ("hist", object_id, scene_id), lambda: list(self.inner.object_history(object_id, scene_id))
        )

    def merges_since(self, version: int, scene_id: str = "default") -> Sequence[MergeEvent]:
        return self._get(
            ("merges", version, scene_id), lambda: list(self.inner.merges_since(version, scene_id))
        )

    def splits_since(self, version: int, scene_id: str = "default") -> Sequence[SplitEvent]:
        return self._get(
            ("splits", version, scene_id), lambda: list(self.inner.splits_since(version, scene_id))
        )

    def resolve(
        self,
        object_id: int,
        at_version: int,
        mode: ResolveMode,
        against_version: int | None = None,
        scene_id: str = "default",
    ) -> Resolution:
        key = ("resolve", object_id, at_version, mode, against_version, scene_id)
        return self._get(
            key, lambda: self.inner.resolve(object_id, at_version, mode, against_version, scene_id)
        )

    def remember(self, record: MemoryRecordIn) -> MemoryRecord:
        raise SandboxRuntimeError("a cached template store is read-only; memory writes need a private copy")

    def recall(
        self, session_id: str | None = None, object_id: int | None = None, text: str | None = None
    ) -> Sequence[MemoryRecord]:
        key = ("recall", session_id, object_id, text)
        return self._get(
            key, lambda: list(self.inner.recall(session_id=session_id, object_id=object_id, text=text))
        )

    def forget(self, memory_id: int) -> bool:
        raise SandboxRuntimeError("a cached template store is read-only; memory writes need a private copy")

    def compact(self, keep_last: int, scene_id: str = "default") -> int:
        raise SandboxRuntimeError("a cached template store is read-only")

    def close(self) -> None:
        self.inner.close()


class ReplayStore:
    """A store seen at a moment of a replay (``now``: the newest version that exists yet) under a
    temporal replay condition:

    ``frozen``: the agent's world stays at ``reference_version`` (every read answers from it).
    ``latest``: the newest map, ids looked up as they are, without following merges (LATEST).
    ``causal``: the newest map, following the merges published so far (the store's own resolve).

    Read-only: memory writes go to the wrapped store.
    """

    def __init__(self, inner: SceneStoreAPI, mode: ResolveMode, reference_version: int, now: int) -> None:
        self.inner = inner
        self.mode = mode
        self.reference_version = reference_version
        self.now = now
        self.url = inner.url

    @property
    def visible(self) -> int:
        return self.reference_version if self.mode is ResolveMode.FROZEN else self.now

    def publish(self, snapshot: SceneModel) -> int:
        raise SandboxRuntimeError("a replay store is read-only")

    def put_artifact(
        self,
        version: int,
        kind: str,
        data: bytes,
        content_type: str = "application/octet-stream",
        scene_id: str = "default",
        *,
        keep: int = 2,
    ) -> ArtifactInfo:
        raise SandboxRuntimeError("a replay store is read-only")

    def get_artifact(
        self, kind: str, version: int | None = None, scene_id: str = "default"
    ) -> Artifact | None:
        return self.inner.get_artifact(kind, min(version or self.visible, self.visible), scene_id)

    def artifact_info(
        self, kind: str, version: int | None = None, scene_id: str = "default"
    ) -> ArtifactInfo | None:
        return self.inner.artifact_info(kind, min(version or self.visible, self.visible), scene_id)

    def latest_version(self, scene_id: str = "default") -> int | None:
        return self.visible

    def _seen(self, model: SceneModel) -> SceneModel:
        # under ``latest`` no merge evidence reaches the agent: the snapshot's lineage is dropped
        if self.mode is ResolveMode.LATEST and (model.merges or model.splits):
            return model.model_copy(update={"merges": (), "splits": ()})
        return model

    def latest(self, scene_id: str = "default") -> SceneModel:
        return self._seen(self.inner.at_version(self.visible, scene_id))

    def at_version(self, version: int, scene_id: str = "default") -> SceneModel:
        return self._seen(self.inner.at_version(min(version, self.visible), scene_id))

    def versions(self, scene_id: str = "default") -> Sequence[int]:
        return [v for v in self.inner.versions(scene_id) if v <= self.visible]

    def get_object(
        self, object_id: int, version: int | None = None, scene_id: str = "default"
    ) -> SceneObject:
        v = self.visible if version is None else min(version, self.visible)
        return self.inner.get_object(object_id, v, scene_id)

    def object_history(
        self, object_id: int, scene_id: str = "default"
    ) -> Sequence[tuple[int, int | None, SceneObject]]:
        return [h for h in self.inner.object_history(object_id, scene_id) if h[0] <= self.visible]

    def merges_since(self, version: int, scene_id: str = "default") -> Sequence[MergeEvent]:
        if self.mode is not ResolveMode.CAUSAL:
            return []
        return [m for m in self.inner.merges_since(version, scene_id) if m.version <= self.visible]

    def splits_since(self, version: int, scene_id: str = "default") -> Sequence[SplitEvent]:
        if self.mode is not ResolveMode.CAUSAL:
            return []
        return [m for m in self.inner.splits_since(version, scene_id) if m.version <= self.visible]

    def resolve(
        self,
        object_id: int,
        at_version: int,
        mode: ResolveMode,
        against_version: int | None = None,
        scene_id: str = "default",
    ) -> Resolution:
        against = self.visible if against_version is None else min(against_version, self.visible)
        at = min(at_version, against)
        if self.mode is ResolveMode.FROZEN:
            return self.inner.resolve(object_id, at, ResolveMode.FROZEN, against, scene_id)
        if self.mode is ResolveMode.LATEST:
            return self.inner.resolve(object_id, at, ResolveMode.LATEST, against, scene_id)
        return self.inner.resolve(object_id, at, mode, against, scene_id)

    def remember(self, record: MemoryRecordIn) -> MemoryRecord:
        return self.inner.remember(record)

    def recall(
        self, session_id: str | None = None, object_id: int | None = None, text: str | None = None
    ) -> Sequence[MemoryRecord]:
        return self.inner.recall(session_id=session_id, object_id=object_id, text=text)

    def forget(self, memory_id: int) -> bool:
        return self.inner.forget(memory_id)

    def compact(self, keep_last: int, scene_id: str = "default") -> int:
        raise SandboxRuntimeError("a replay store is read-only")

    def close(self) -> None:
        return None


@dataclass
class Applied:
    """What executing one decision did."""

    ok: bool
    error: str | None = None
    answer: Answer | None = None  # what a read tool answered (None: not a read tool, or no answer)
    accepted: bool = False
    warned: bool = False
    message: str = ""
    redirects: list[tuple[int, int]] = field(default_factory=list)
    gate_status: str | None = None


def _refs_in(obj: object, out: list[ResolvedRef]) -> None:
    """Every ``ResolvedRef`` inside a typed result (how each requested id was resolved)."""
    if isinstance(obj, ResolvedRef):
        out.append(obj)
    elif isinstance(obj, BaseModel):
        for name in type(obj).model_fields:
            _refs_in(getattr(obj, name), out)
    elif isinstance(obj, list | tuple):
        for v in obj:
            _refs_in(v, out)
    elif isinstance(obj, dict):
        for v in obj.values():
            _refs_in(v, out)


class World:
    """One case's isolated state. Create with ``World.open``; call ``close`` when done."""

    def __init__(
        self,
        store: SceneStoreAPI,
        scene: EvalScene,
        version: int,
        path: Path | None = None,
        embeddings: bool = False,
        revalidate: bool = True,
    ) -> None:
        """``store`` is the case's own (``path`` set: removed on close) or a shared read-only one."""
        from router import ConfirmationGate
        from tools import SearchConfig, ToolConfig, ToolContext

        self.store = store
        self.scene = scene
        self.version = version
        self.path = path
        self.ctx = ToolContext(store, ToolConfig(search=SearchConfig(embeddings=embeddings)))
        self.gate = ConfirmationGate(self.ctx, revalidate=revalidate)
        self.session_id = "default"
        self._operator_pose()

    def _operator_pose(self) -> None:
        """The headset always reports the operator's pose: here, at the scene's first named place
        (the door, usually), facing the room's centre."""
        import math

        from tools import Pose2D

        room = self.scene.layout.room
        cx, cy = (room.min[0] + room.max[0]) / 2, (room.min[1] + room.max[1]) / 2
        px, py = (
            (self.scene.layout.places[0].point[:2])
            if self.scene.layout.places
            else (room.min[0] + 0.5, room.min[1] + 0.5)
        )
        self.ctx.set_operator_pose(self.session_id, Pose2D(x=px, y=py, yaw=math.atan2(cy - py, cx - px)))

    @classmethod
    def open(cls, bank: SceneBank, scene: str, version: int, private: bool) -> World:
        if private:
            store, path = bank.private(scene, version)
            return cls(
                store,
                bank.scenes[scene],
                version,
                path,
                embeddings=bank.embeddings,
                revalidate=bank.revalidate,
            )
        return cls(
            bank.shared(scene, version),
            bank.scenes[scene],
            version,
            embeddings=bank.embeddings,
            revalidate=bank.revalidate,
        )

    def close(self) -> None:
        if self.path is not None:
            self.store.close()
            for suffix in ("", "-wal", "-shm"):
                Path(str(self.path) + suffix).unlink(missing_ok=True)

    # -- setup ---------------------------------------------------------------------------------
    def setup(self, history: History) -> None:
        from router import parse_decision

        for m in history.memory:
            self.store.remember(
                MemoryRecordIn(
                    kind=MemoryKind(m.kind),
                    text=m.text,
                    object_id=m.object_id,
                    point=m.point,
                    name=m.name,
                    scene_version=self.version,
                )
            )
        if history.highlights:
            self.ctx.session(self.session_id).highlights = list(history.highlights)
        if history.running_mission is not None:
            from router import MissionArguments, MissionDecision

            d = MissionDecision(
                name=history.running_mission.mission,
                arguments=MissionArguments(target_ids=history.running_mission.target_ids),
            )
            out = self.gate.propose(d, session_id=self.session_id)
            if out.proposal_id is None:
                raise SandboxRuntimeError(f"could not stage the running mission: {out.message}")
            acc = self.gate.accept(out.proposal_id, role="operator")
            if acc.status.value != "executed":
                raise SandboxRuntimeError(f"could not start the running mission: {acc.message}")
        if history.pending is not None:
            out = self.gate.propose(parse_decision(history.pending), session_id=self.session_id)
            if out.proposal_id is None:
                raise SandboxRuntimeError(f"could not stage the pending proposal: {out.message}")

    # -- state ---------------------------------------------------------------------------------
    def _goal(self, p: Any) -> Goal:
        mission = None if p.mission == "navigate" else p.mission
        return Goal(
            action=p.tool,
            mission=mission,
            target_ids=[t.resolved_id for t in p.targets],
            points=[(w.pose.x, w.pose.y, 0.0) for w in p.waypoints],
            place=(p.arguments or {}).get("place") if isinstance(p.arguments, dict) else None,
        )

    def state(self) -> State:
        s = self.ctx.session(self.session_id)
        look = tuple(s.look_at) if s.look_at is not None else None
        memory = [
            {"id": r.id, "kind": r.kind.value, "object_id": r.object_id, "name": r.name, "text": r.text}
            for r in self.store.recall()
        ]
        pending = [
            self._goal(p)
            for p in sorted(self.ctx.proposals.list(status="pending"), key=lambda p: p.created_at)
        ]
        released = []
        active = 0
        for m in self.ctx.robot.missions():
            p = self.ctx.proposals.get(m.proposal_id)
            released.append(self._goal(p))
            if m.status in ("accepted", "running"):
                active += 1
        return State(
            highlights=list(s.highlights),
            look_at_object=s.look_at_object,
            look_at=(look[0], look[1], look[2]) if look is not None and len(look) == 3 else None,
            memory=memory,
            pending=pending,
            released=released,
            active_missions=active,
        )

    def newest_pending(self) -> str | None:
        items = self.ctx.proposals.list(session_id=self.session_id, status="pending")
        return max(items, key=lambda p: p.created_at).proposal_id if items else None

    # -- execution -----------------------------------------------------------------------------
    def apply(self, decision: Mapping[str, Any]) -> Applied:
        """Execute a decision the way the deployed path does: tools for read / session calls, the
        confirmation gate for robot-directed ones, the gate's accept / decline for a confirm."""
        from pydantic import ValidationError

        from router import parse_decision
        from tools import ToolError, VLMNotConfiguredError, execute

        try:
            d = parse_decision(dict(decision))
        except ValidationError as exc:
            return Applied(ok=False, error="invalid_decision", message=str(exc.errors()[0]["msg"]))
        kind = d.kind
        if kind in ("clarify", "refuse", "no_call"):
            return Applied(ok=True, warned=kind != "no_call")
        if kind == "confirm":
            pid = getattr(d, "proposal_id", None) or self.newest_pending()
            if pid is None:
                return Applied(ok=False, error="no pending proposal", warned=True)
            try:
                if getattr(d, "accept", False):
                    out = self.gate.accept(pid, role="operator")
                else:
                    out = self.gate.decline(pid, role="operator")
            except Exception as exc:  # the gate's typed errors: an unknown proposal id
                return Applied(ok=False, error=f"{type(exc).__name__}: {exc}", warned=True)
            status = out.status.value
            return Applied(
                ok=status in ("executed", "declined"),
                accepted=status == "executed",
                warned=status in ("reask", "refused") or bool(out.redirects),
                message=out.message,
                redirects=[(r.from_id, r.to_id) for r in out.redirects],
                gate_status=status,
            )
        name = getattr(d, "name", "")
        if kind == "mission" or name in ROBOT_TOOLS:
            out = self.gate.propose(d, session_id=self.session_id)
            status = out.status.value
            return Applied(
                ok=status == "proposed", warned=status != "proposed", message=out.message, gate_status=status
            )
        try:
            result = execute(
                self.ctx, name, dict(getattr(d, "arguments", {}) or {}), session_id=self.session_id
            )
        except VLMNotConfiguredError as exc:
            # offline there is no VLM: the call was validated and reached it; counted in the report. What
            # can be checked is the object the question is put to the VLM about (marked on the plan
            # view); an id that does not resolve is the tool's typed error, as with a VLM
            oid = (getattr(d, "arguments", {}) or {}).get("object_id")
            ids: list[int] = []
            if isinstance(oid, int) and not isinstance(oid, bool):
                try:
                    ids = [self.ctx.resolve(self.ctx.view(), oid)[1].resolved_id]
                except ToolError as err:
                    return Applied(ok=False, error=f"{type(err).__name__}", message=str(err), warned=True)
            return Applied(
                ok=True, answer=Answer(ids), message=f"vlm_unavailable: {exc}", gate_status="vlm_unavailable"
            )
        except ToolError as exc:
            return Applied(ok=False, error=f"{type(exc).__name__}", message=str(exc), warned=True)
        refs: list[ResolvedRef] = []
        _refs_in(result, refs)
        redirects = [(r.requested_id, r.resolved_id) for r in refs if r.via_merge]
        return Applied(ok=True, answer=answer_of(result), redirects=redirects, warned=bool(redirects))


def scenes_needed(items: Iterable[Any]) -> set[tuple[str, int]]:
    return {(i.scene, i.scene_version) for i in items}
