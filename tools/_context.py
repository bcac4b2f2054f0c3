"""The long-lived state the tools run against: the store, the sessions, the proposals and the robot."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Literal

from scene_model import (
    AgentStateStore,
    EventDraft,
    MemoryKind,
    MemoryRecord,
    ObjectStatus,
    ResolveMode,
    ResolveStatus,
    RobotPose,
    SceneModel,
    SceneModelError,
    SceneObject,
    SceneStoreAPI,
    StoreRuntimeError,
    UnknownObjectError,
    UnknownVersionError,
)

from ._config import ToolConfig
from ._dispatch import Dispatcher
from ._errors import (
    ProposalStateError,
    SceneEmptyError,
    StoreFailureError,
    ToolError,
    UnknownMissionError,
    UnknownObjectIdError,
    UnknownPlaceError,
    UnknownSceneVersionError,
    UnresolvableObjectError,
    ViewpointUnavailableError,
)
from ._events import Clock, Event, EventBus, EventSource, SimClock
from ._geometry import initial_robot_pose
from ._proposals import ProposalBook
from ._reinspect import ReinspectTracker
from ._results import MissionInfo, Proposal
from ._robot import RobotGateway
from ._session import SessionState
from ._types import Pose2D, ResolvedRef
from ._view import SceneView
from .robots import sim_gateway

IDENTITY_VERSIONS = 16  # map versions whose object identities first_seen_at keeps
_CATCH_UP = 1000  # at most this many versions announced in one poll (the newest)


class ToolContext:
    """The long-lived state the tools run against. Thread-safe; one per server process.

    ``ToolContext(store)`` uses a simulated clock and the simulated robot (``tools.robots.sim_gateway``: the
    ``SimAdapter`` behind the ``AdapterGateway``, like every robot); the server passes a
    ``WallClock`` and steps ``advance()`` from a timer.
    """

    def __init__(
        self,
        store: SceneStoreAPI,
        config: ToolConfig | None = None,
        *,
        robot: RobotGateway | None = None,
        clock: Clock | None = None,
        state: AgentStateStore | None = None,
        events: EventSource | None = None,
    ) -> None:
        self.store = store
        self.config = config or ToolConfig()
        self.clock: Clock = clock or SimClock()
        self.robot: RobotGateway = robot or sim_gateway(self.config.robot)
        # one process: an in-memory bus; the server passes ``DurableEventBus`` (the store's event log)
        self.events: EventSource = events or EventBus(self.clock)
        # the agent's state: the server passes the store's database (``agent_state_for``); alone, a
        # private in-memory SQLite database runs the same statements
        self.state = state or AgentStateStore("sqlite://")
        # a durable bus is the state store's own event log: each change writes its event in its own
        # transaction (a crash between the two cannot lose one); the in-memory bus publishes after
        in_tx = self.events.writes_to(self.state)
        self.proposals = ProposalBook(
            self.state,
            self.clock.now,
            self.config.proposal_ttl_s,
            self._proposal_changed,
            scene_id=self.config.scene_id,
            robot_id=self.config.robot_id,
            in_tx=in_tx,
        )
        self.dispatcher = Dispatcher(
            self.state,
            self.robot,
            robot_id=self.config.robot_id,
            now=self.clock.now,
            proposal=self.proposals.get,
            released=self.proposals.released,
            wait_s=self.config.dispatch_wait_s,
            proposal_event=self.proposals.emit,
            mission_event=self._mission_event if in_tx else None,
        )
        self._sessions: dict[str, SessionState] = {}
        # several server processes share a PostgreSQL store: a cached session is checked against the
        # stored row_version before use (one indexed read); SQLite has one serving process
        self.shared_state = self.state.backend == "postgresql"
        self.owner_of: Callable[[str], str | None] | None = None  # the server's session owners
        self._lock = threading.RLock()
        self._view: SceneView | None = None
        self._checked_at = -math.inf
        self._memory: tuple[MemoryRecord, ...] | None = None
        self._memory_at = -math.inf
        self._last_announced: int | None = None
        self._identities: dict[int, dict[int, float]] = {}  # version -> {object id: first_seen}
        self.reinspect = ReinspectTracker(self._current_object, self.config.reinspect_wait_s)
        self.robot.on_update(self._mission_changed)
        self.events.subscribe(self._on_event)  # another worker's cancel_request (tools._events)

    # -- sessions -----------------------------------------------------------------------------
    def session(self, session_id: str = "default", *, create: bool = True) -> SessionState:
        """The session's state (cached here, loaded from the store when another process or an earlier
        run wrote it); with ``create=False`` an unknown session gets a throw-away state that is not kept
        (a read in a session nobody opened creates nothing)."""
        with self._lock:
            s = self._sessions.get(session_id)
            if s is not None and (not self.shared_state or self._fresh(session_id, s)):
                return s
            rec = self.state.load_session(session_id)
            if rec is not None:
                s = SessionState.from_body(session_id, self.config.history_limit, rec.body)
                s.owner = rec.owner
                s.stored_version = rec.row_version
                self._sessions[session_id] = s
                return s
            if s is not None:
                return s  # kept here, not stored yet
            s = SessionState(session_id, self.config.history_limit)
            if create:
                self._sessions[session_id] = s
            return s

    def save_session(self, session_id: str) -> None:
        """Write a kept session's state to the store (after every tool call and pose update)."""
        with self._lock:
            s = self._sessions.get(session_id)
        if s is None:
            return
        if self.owner_of is not None:
            s.owner = self.owner_of(session_id) or s.owner
        s.stored_version = self.state.save_session(
            session_id, scene_id=self.config.scene_id, owner=s.owner, now=self.clock.now(), body=s.to_body()
        )

    def _fresh(self, session_id: str, s: SessionState) -> bool:
        """Whether the cached copy is the stored one (another worker may have written it since)."""
        try:
            v = self.state.session_version(session_id)
        except StoreRuntimeError:
            return True  # the store is away: serve the cached copy
        return v is None or v == s.stored_version

    def close_state(self) -> None:
        """Give up the dispatcher lease, stop the event feed and close the agent state store (the
        server's shutdown)."""
        self.dispatcher.close()
        self.events.close()
        self.state.close()

    def has_session(self, session_id: str) -> bool:
        with self._lock:
            return session_id in self._sessions or self.state.load_session(session_id) is not None

    def drop_session(self, session_id: str) -> bool:
        """Forget a session's state (highlights, view, operator pose, history); True when it existed."""
        with self._lock:
            here = self._sessions.pop(session_id, None) is not None
        return self.state.delete_session(session_id) or here

    # -- scene --------------------------------------------------------------------------------
    def first_seen_at(self, version: int) -> dict[int, float] | None:
        """Each object's ``first_seen`` in the map at ``version`` (kept for a few versions), or None when
        that version is no longer stored. An id whose object now has a later ``first_seen`` was given to
        another object since: it no longer names what a turn at ``version`` talked about."""
        with self._lock:
            hit = self._identities.get(version)
        if hit is not None:
            return hit
        try:
            ids = {o.id: o.first_seen for o in self.view(version).scene.objects}
        except UnknownSceneVersionError:
            return None
        with self._lock:
            if len(self._identities) >= IDENTITY_VERSIONS:
                self._identities.pop(next(iter(self._identities)))
            self._identities[version] = ids
        return ids

    def view(self, version: int | None = None) -> SceneView:
        """The latest snapshot (cached per version), or the one at ``version``."""
        sid = self.config.scene_id
        try:
            if version is not None:
                if self._view is not None and self._view.version == version:
                    return self._view
                return SceneView(self.store.at_version(version, sid))
            cached = self._view
            now = time.monotonic()
            if cached is not None and now - self._checked_at < self.config.version_check_s:
                return cached
            latest = self.store.latest_version(sid)
            self._checked_at = now
            if latest is None:
                raise SceneEmptyError("nothing has been published to the scene yet")
            if cached is not None and cached.version == latest:
                return cached
            view = SceneView(self.store.latest(sid))
        except UnknownVersionError as exc:
            raise UnknownSceneVersionError(exc.reason, field="version") from exc
        except StoreRuntimeError as exc:
            raise StoreFailureError(f"the scene store failed: {exc.reason}") from exc
        with self._lock:
            if self._view is None or view.version > self._view.version:
                self._view = view
        self._ensure_robot_pose(view)
        return view

    def scene_with_robot(self, version: int | None = None) -> SceneModel:
        """The snapshot with the robot gateway's current pose filled in (the simulated robot's pose)."""
        scene = self.view(version).scene
        pose = self.robot.pose()
        if pose is None:
            return scene
        z = scene.bounds.floor_z
        rp = RobotPose(position=(pose.x, pose.y, z), yaw=pose.yaw, timestamp=max(0.0, self.clock.now()))
        return scene.model_copy(update={"robot": rp})

    def _ensure_robot_pose(self, view: SceneView) -> None:
        if self.robot.pose() is not None:
            return
        self.robot.set_pose(initial_robot_pose(view, self.config))

    def resolve(
        self, view: SceneView, object_id: int, field: str = "object_id"
    ) -> tuple[SceneObject, ResolvedRef]:
        """Resolve ``object_id`` through the store's merge lineage (causal mode, against ``view``)."""
        obj = view.by_id.get(object_id)
        if obj is not None and obj.status is ObjectStatus.ACTIVE:
            return obj, ResolvedRef(
                requested_id=object_id,
                resolved_id=object_id,
                via_merge=False,
                scene_version=view.version,
                chain=[object_id],
            )
        try:
            res = self.store.resolve(
                object_id,
                view.version,
                ResolveMode.CAUSAL,
                against_version=view.version,
                scene_id=view.scene.scene_id,
            )
        except UnknownObjectError as exc:
            raise UnknownObjectIdError(
                f"object {object_id} does not exist in scene version {view.version}", field=field
            ) from exc
        except StoreRuntimeError as exc:
            raise StoreFailureError(f"the scene store failed: {exc.reason}") from exc
        except SceneModelError as exc:
            raise UnknownObjectIdError(exc.reason, field=field) from exc
        if res.status is ResolveStatus.UNKNOWN:
            raise UnknownObjectIdError(
                f"object {object_id} does not exist in scene version {view.version}", field=field
            )
        if res.status is ResolveStatus.AMBIGUOUS:
            raise UnresolvableObjectError(
                f"object {object_id} was split into {list(res.candidates)}; say which one",
                field=field,
                candidates=res.candidates,
            )
        if res.status is ResolveStatus.DANGLING or res.resolved_id is None:
            raise UnresolvableObjectError(
                f"object {object_id} is no longer in the map ({res.reason or 'removed'})", field=field
            )
        survivor = view.by_id.get(res.resolved_id) or res.object
        if survivor is None:
            raise UnresolvableObjectError(
                f"object {object_id} resolved to {res.resolved_id}, which is absent", field=field
            )
        return survivor, ResolvedRef(
            requested_id=object_id,
            resolved_id=res.resolved_id,
            via_merge=res.via_merge,
            scene_version=view.version,
            chain=list(res.chain) or [object_id, res.resolved_id],
        )

    # -- places and memory --------------------------------------------------------------------
    def places(self) -> dict[str, MemoryRecord]:
        """Named places (memory records of kind ``place``), newest per name, by lower-case name."""
        out: dict[str, MemoryRecord] = {}
        for rec in self._recall():
            if rec.kind is MemoryKind.PLACE and rec.name:
                key = rec.name.strip().lower()
                if key not in out or rec.created_at >= out[key].created_at:
                    out[key] = rec
        return out

    def place_point(self, name: str, field: str = "place") -> list[float]:
        rec = self.places().get(name.strip().lower())
        if rec is None:
            known = ", ".join(sorted(self.places())) or "none"
            raise UnknownPlaceError(f"no place named {name!r} (known: {known})", field=field)
        if rec.point is not None:
            return list(rec.point)
        if rec.object_id is not None:
            obj, _ = self.resolve(self.view(), rec.object_id, field=field)
            return list(obj.centroid)
        raise UnknownPlaceError(f"place {name!r} has neither a point nor an object", field=field)

    def _recall(self, object_id: int | None = None) -> Sequence[MemoryRecord]:
        """Every memory record (or one object's), read through a cache that this context's own
        ``remember`` / ``forget`` invalidate and that expires after ``config.memory_cache_s``."""
        now = time.monotonic()
        with self._lock:
            cached = self._memory
            fresh = cached is not None and now - self._memory_at < self.config.memory_cache_s
        if not fresh:
            try:
                cached = tuple(self.store.recall())
            except StoreRuntimeError as exc:
                raise StoreFailureError(f"the memory store failed: {exc.reason}") from exc
            with self._lock:
                self._memory, self._memory_at = cached, now
        assert cached is not None
        return cached if object_id is None else tuple(r for r in cached if r.object_id == object_id)

    def memory_changed(self) -> None:
        with self._lock:
            self._memory = None

    # -- viewpoints ---------------------------------------------------------------------------
    def viewpoint_pose(self, which: Literal["robot", "operator"], session_id: str) -> Pose2D:
        if which == "robot":
            if self.robot.pose() is None:
                self.view()  # sets the initial pose from the scene
            pose = self.robot.pose()
            if pose is None:
                raise ViewpointUnavailableError("the robot's pose is unknown", field="viewpoint")
            return pose
        s = self.session(session_id)
        if s.operator_pose is None:
            raise ViewpointUnavailableError(
                "the operator's pose is unknown in this session (the headset reports it); use viewpoint 'robot'",
                field="viewpoint",
            )
        return s.operator_pose

    def set_operator_pose(self, session_id: str, pose: Pose2D) -> None:
        self.session(session_id).operator_pose = pose
        self.save_session(session_id)

    # -- robot ----------------------------------------------------------------------------------
    def execute_proposal(self, proposal_id: str) -> MissionInfo:
        """Release an ACCEPTED proposal to the robot; once, across every process on the store (a second
        call returns the same mission).

        The gate (router/gate.py) calls this after marking the proposal accepted and re-validating it.
        """
        p = self.proposals.get(proposal_id)
        if p.status != "accepted":
            raise ProposalStateError(
                f"proposal {proposal_id} is {p.status}; only an accepted proposal is released",
                field="proposal_id",
            )
        if p.mission_id is not None:
            return self.dispatcher.mission(p)
        return self.dispatcher.release(proposal_id)  # claims the outbox row: sent once across processes

    def mission_of(self, proposal: Proposal) -> MissionInfo | None:
        """A released proposal's mission (from this process's robot or the store), else None."""
        if proposal.mission_id is None:
            return None
        return self.dispatcher.mission(proposal)

    def cancel_all(self, mission_id: str | None = None) -> list[str]:
        """Cancel one running mission, or every one; returns the ids cancelled. The dispatcher cancels
        through its gateway; another worker (whose gateway drives nothing) asks the dispatcher with a
        ``cancel_request`` event and waits, at most ``dispatch_wait_s``, for the stored outcome."""
        if self.dispatcher.lead():
            return self.robot.cancel(mission_id, self.clock.now())
        if mission_id is not None:
            targets = self.dispatcher.status(mission_id)[1]  # UnknownMissionError for an id no mission has
        else:
            targets = self.dispatcher.stored()
        targets = [m for m in targets if m.status in ("accepted", "running")]
        if not targets:
            return []
        ids = {m.proposal_id: m.mission_id for m in targets}
        self.events.publish(
            "cancel_request", {"missions": [{"mission_id": v, "proposal_id": k} for k, v in ids.items()]}
        )
        deadline = time.monotonic() + self.config.dispatch_wait_s
        done: dict[str, str] = {}
        while len(done) < len(ids) and time.monotonic() < deadline:
            for pid in ids.keys() - done.keys():
                m = self.state.mission_of(pid)
                if m is not None and m.state not in ("accepted", "running"):
                    done[pid] = m.state
            time.sleep(0.02)
        return [ids[p] for p in ids if done.get(p) == "cancelled"]

    def _on_event(self, e: Event) -> None:
        """The dispatcher cancels the missions another worker's ``cancel_request`` names (when they
        are still this process's: mission ids count per dispatcher, so the proposal must match)."""
        if e.type != "cancel_request" or not self.dispatcher.lead():
            return
        wanted = e.data.get("missions")
        for want in wanted if isinstance(wanted, list) else []:
            try:
                live = self.robot.mission(str(want["mission_id"]))
            except UnknownMissionError:
                continue
            if live.proposal_id == want["proposal_id"]:
                self.robot.cancel(live.mission_id, self.clock.now())

    def advance(self, dt: float | None = None) -> None:
        """Step the simulated clock by ``dt`` (SimClock only), then the robot, expiries and scene polling."""
        if dt is not None:
            if not isinstance(self.clock, SimClock):
                raise TypeError("advance(dt) needs a SimClock; with a wall clock call advance()")
            self.clock.advance(dt)
        self.robot.advance(self.clock.now())
        try:
            self.proposals.expire_due()
            self.dispatcher.drain()
        except StoreRuntimeError:
            pass  # the store is unreachable: nothing moved; the next tick retries
        latest = self.poll_scene()
        if latest is not None and self.reinspect.awaiting():
            try:
                self.reinspect.poll(self.view(), self.clock.now())
            except (StoreRuntimeError, ToolError):
                pass  # no readable view now: the next tick measures

    def poll_scene(self) -> int | None:
        """Announce the scene's new versions on the event bus, each one, oldest first (called from the
        server's timer). Every worker polls: the key makes the N announcements of one version one
        event, and since each worker announces every version after the last one the log holds (not
        just the newest it sees), a version's event always comes before the next version's."""
        sid = self.config.scene_id
        try:
            latest = self.store.latest_version(sid)
            if self._last_announced is None:
                self._last_announced = self._announced_upto(sid, latest)
            last = self._last_announced
            if latest is None or latest <= last:
                return latest
            new = [latest] if latest == last + 1 else [v for v in self.store.versions(sid) if v > last]
            for v in new[-_CATCH_UP:]:
                self.events.publish(
                    "scene_version", {"scene_id": sid, "version": v}, key=f"scene_version:{sid}:{v}"
                )
                self._last_announced = v
        except StoreRuntimeError:
            return None  # the next tick retries from the last version announced
        return latest

    def _announced_upto(self, sid: str, latest: int | None) -> int:
        """Where this process's announcements start: after the newest version of the scene the event
        log announced (another worker, an earlier run), else before the newest one (0: none yet)."""
        prefix = f"scene_version:{sid}:"
        key = self.events.last_key(prefix)
        if key is not None and key[len(prefix) :].isdigit():
            return int(key[len(prefix) :])
        return 0 if latest is None else latest - 1

    # -- events -------------------------------------------------------------------------------
    def _proposal_changed(self, p: Proposal) -> None:
        self.events.publish("proposal", p.model_dump(mode="json"), session_id=p.session_id)

    def _current_object(self, view: SceneView, object_id: int) -> SceneObject | None:
        """The object ``object_id`` is now (through merges), None when it is gone."""
        try:
            return self.resolve(view, object_id, field="target_ids")[0]
        except ToolError:
            return None

    def _mission_event(self, info: MissionInfo) -> EventDraft:
        return EventDraft("mission", info.model_dump(mode="json"), None, self.clock.now())

    def _mission_changed(self, info: MissionInfo) -> None:
        self.dispatcher.record(info)  # with its event, when the bus is the store's log
        if info.mission == "reinspect":
            try:
                self.reinspect.changed(info, self.view(), self.clock.now())
            except (StoreRuntimeError, ToolError):
                pass  # no readable view: the report starts at the next update
        if self.dispatcher.mission_event is None:
            self.events.publish("mission", info.model_dump(mode="json"))
