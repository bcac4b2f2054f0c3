"""Baselines for reinspect missions: the live mapper holds a frozen copy of its map for each reinspect
mission the tools are running, so that the views the robot takes on the mission are also rendered by the
map *as it was when the mission started* (``SemanticMapper.hold_baseline``; the reinspect report's
"before" for a new view, ``tools/_reinspect.py``).

The mapper and the tools may run in different processes (``cogreal map ros2`` beside ``cogreal serve``)
or in one (``cogreal demo``, the robot-loop benchmark); their shared channel is the store, whose agent
tables hold the missions (``scene_model.AgentStateStore.active_missions``). ``ReinspectBaselines.poll``
(the live loop calls it before each frame, at most every ``poll_s``) reads the scene's reinspect missions
that are running or ended a moment ago, holds a baseline keyed by the mission's proposal id for each one
it has not seen (so one that started and ended between two polls still gets one before the frames it
took are fused), and releases a baseline ``linger_s`` after its mission ended (the frames taken up to
the mission's end may still be queued for the mapper: they are rendered by the baseline when they are
fused). The baseline is the map as it is at the poll: every frame fused before it (the start map's, and
the frames of the mission's first moments that were fused before the poll saw it). A mission
that finds no free place (``SemanticsConfig.quality_baselines`` held by active missions) waits for one
(counted in ``skipped``); a store that cannot be read is retried at the next poll (``errors``). Nothing
here fails the mapper.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Protocol

from pydantic import BaseModel, ConfigDict, Field

from scene_model import MissionBrief, SceneModelError

from ._errors import SemanticsInputError

log = logging.getLogger(__name__)


class BaselineConfig(BaseModel):
    """``LiveConfig.baselines``: when the live mapper holds map baselines for reinspect missions."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = Field(
        default=True,
        description="hold a baseline per active reinspect mission of the scene (needs the semantic layer's "
        "prediction: synchronous or foreground semantics) read from the store's agent tables",
    )
    scene_id: str | None = Field(
        default=None, min_length=1, description="the missions' scene (None: the scene the mapper publishes)"
    )
    poll_s: float = Field(
        default=0.1,
        gt=0,
        description="read the missions at most this often (the loop reads them before a frame: one indexed "
        "read, well under a millisecond on SQLite)",
    )
    linger_s: float = Field(
        default=10.0,
        ge=0,
        description="keep a baseline this long after its mission ended: the frames taken up to its end may "
        "still wait for the mapper",
    )


class MissionSource(Protocol):
    """Where the missions are read (``scene_model.AgentStateStore``)."""

    def active_missions(
        self, kind: str | None = None, scene_id: str | None = None, *, ended_within_s: float = 0.0
    ) -> list[MissionBrief]: ...


class BaselineHolder(Protocol):
    """What holds the baselines (``SemanticMapper``)."""

    def hold_baseline(self, key: str) -> int: ...

    def release_baseline(self, key: str) -> bool: ...

    def held_baselines(self) -> dict[str, int]: ...


class ReinspectBaselines:
    """Holds ``holder``'s baselines for the reinspect missions of ``scene_id`` in ``source``."""

    def __init__(
        self,
        holder: BaselineHolder,
        source: MissionSource,
        scene_id: str,
        config: BaselineConfig | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        limit: int = 4,
    ) -> None:
        self.holder, self.source, self.scene_id = holder, source, scene_id
        self.config = config or BaselineConfig()
        self.clock = clock
        self.limit = limit  # the holder's bound (SemanticsConfig.quality_baselines)
        self._last_poll = -float("inf")
        self._mine: dict[str, float | None] = {}  # key -> when its mission was seen ended (None: active)
        self._done: OrderedDict[str, None] = OrderedDict()  # keys not to hold again (bounded)
        self._first = True
        self.held: dict[str, int] = {}  # every baseline held so far: key -> its generation
        self.polls = 0
        self.skipped = 0  # polls at which a mission found no free place
        self.errors = 0  # polls whose read of the store failed
        self.last_error: str | None = None

    def poll(self, *, force: bool = False) -> None:
        """At most every ``poll_s`` (``force``: now): hold a baseline for each reinspect mission not seen
        before that is active or ended since the last poll (a mission shorter than the polls' interval: its
        last frames are still to be fused), release those whose mission ended ``linger_s`` ago. Missions
        that had ended before the first poll are not held."""
        now = self.clock()
        if not force and now - self._last_poll < self.config.poll_s:
            return
        self._last_poll = now
        self.polls += 1
        try:
            # ended "recently" on the tools' clock: within linger_s + a few polls of the newest update
            window = self.config.linger_s + 4 * self.config.poll_s
            got = self.source.active_missions("reinspect", self.scene_id, ended_within_s=window)
        except (SceneModelError, OSError, ValueError) as exc:
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            log.warning("baselines: cannot read the active missions: %s", self.last_error)
            return
        active = {m.proposal_id for m in got if m.active}
        if self._first:  # what had ended before the mapper looked is not its business
            self._first = False
            for m in got:
                if not m.active:
                    self._forget(m.proposal_id)
        for key, ended in list(self._mine.items()):
            if key in active:
                continue
            if ended is None:
                self._mine[key] = now  # seen ended now: its last frames may still be on their way
            elif now - ended >= self.config.linger_s:
                self._release(key)
        for m in got:
            key = m.proposal_id
            if key in self._mine or key in self._done:
                continue
            if len(self.holder.held_baselines()) >= self.limit:
                self._evict_ended()
            try:
                self.held[key] = self.holder.hold_baseline(key)
            except SemanticsInputError as exc:
                self.skipped += 1
                self.last_error = str(exc)
                continue
            self._mine[key] = None if m.active else now

    def _forget(self, key: str) -> None:
        self._done[key] = None
        while len(self._done) > 1024:
            self._done.popitem(last=False)

    def _release(self, key: str) -> None:
        self.holder.release_baseline(key)
        del self._mine[key]
        self._forget(key)

    def _evict_ended(self) -> None:
        """Release the baseline whose mission ended first (none: every place is an active mission's)."""
        ended = sorted((t, k) for k, t in self._mine.items() if t is not None)
        if ended:
            self._release(ended[0][1])

    def close(self) -> None:
        for key in list(self._mine):
            self._release(key)
