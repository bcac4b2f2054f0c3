"""Baselines for reinspect missions: the live mapper holds a frozen copy of its map for each reinspect
mission the tools are running, so that the views the robot takes on the mission are also rendered by the
map *as it was when the mission started* (``SemanticMapper.hold_baseline``; the reinspect report's
"before" for a new view, ``tools/_reinspect.py``).

The mapper and the tools may run in different processes (``cogreal map ros2`` beside ``cogreal serve``)
or in one (``cogreal demo``, the robot-loop benchmark); their shared channel is the store, whose agent
tables hold the missions (``scene_model.AgentStateStore.active_missions``). ``ReinspectBaselines.poll``
(the live loop calls it before each frame, at most every ``poll_s``) reads the scene's active reinspect
missions, holds a baseline keyed by the mission's proposal id for each one it has not seen, and releases
a baseline ``linger_s`` after its mission is no longer active (the frames taken up to the mission's end
may still be queued for the mapper: they are rendered by the baseline when they are fused). A mission
that finds no free place (``SemanticsConfig.quality_baselines`` held by active missions) waits for one
(counted in ``skipped``); a store that cannot be read is retried at the next poll (``errors``). Nothing
here fails the mapper.
"""

from __future__ import annotations

import logging
import time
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
    poll_s: float = Field(default=0.5, gt=0, description="read the active missions at most this often")
    linger_s: float = Field(
        default=10.0,
        ge=0,
        description="keep a baseline this long after its mission ended: the frames taken up to its end may "
        "still wait for the mapper",
    )


class MissionSource(Protocol):
    """Where the missions are read (``scene_model.AgentStateStore``)."""

    def active_missions(self, kind: str | None = None, scene_id: str | None = None) -> list[MissionBrief]: ...


class BaselineHolder(Protocol):
    """What holds the baselines (``SemanticMapper``)."""

    def hold_baseline(self, key: str) -> int: ...

    def release_baseline(self, key: str) -> bool: ...

    def held_baselines(self) -> dict[str, int]: ...


class ReinspectBaselines:
    """Holds ``holder``'s baselines for the active reinspect missions of ``scene_id`` in ``source``."""

    def __init__(
        self,
        holder: BaselineHolder,
        source: MissionSource,
        scene_id: str,
        config: BaselineConfig | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.holder, self.source, self.scene_id = holder, source, scene_id
        self.config = config or BaselineConfig()
        self.clock = clock
        self._last_poll = -float("inf")
        self._mine: dict[str, float | None] = {}  # key -> when its mission was seen ended (None: active)
        self.held: dict[str, int] = {}  # every baseline held so far: key -> its generation
        self.polls = 0
        self.skipped = 0  # polls at which an active mission found no free place
        self.errors = 0  # polls whose read of the store failed
        self.last_error: str | None = None

    def poll(self, *, force: bool = False) -> None:
        """At most every ``poll_s`` (``force``: now): hold a baseline for each newly seen active reinspect
        mission, release those whose mission ended ``linger_s`` ago."""
        now = self.clock()
        if not force and now - self._last_poll < self.config.poll_s:
            return
        self._last_poll = now
        self.polls += 1
        try:
            active = self.source.active_missions("reinspect", self.scene_id)
        except (SceneModelError, OSError) as exc:
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            log.warning("baselines: cannot read the active missions: %s", self.last_error)
            return
        keys = [m.proposal_id for m in active]
        for key, ended in list(self._mine.items()):
            if key in keys:
                continue
            if ended is None:
                self._mine[key] = now  # seen ended now: its last frames may still be on their way
            elif now - ended >= self.config.linger_s:
                self.holder.release_baseline(key)
                del self._mine[key]
        for key in keys:
            if key in self._mine:
                continue
            if len(self.holder.held_baselines()) >= self._limit():
                self._evict_ended()
            try:
                self.held[key] = self.holder.hold_baseline(key)
            except SemanticsInputError as exc:
                self.skipped += 1
                self.last_error = str(exc)
                continue
            self._mine[key] = None

    def _limit(self) -> int:
        cfg = getattr(self.holder, "config", None)
        return int(getattr(cfg, "quality_baselines", 4))

    def _evict_ended(self) -> None:
        """Release the baseline whose mission ended first (none: every place is an active mission's)."""
        ended = sorted((t, k) for k, t in self._mine.items() if t is not None)
        if ended:
            key = ended[0][1]
            self.holder.release_baseline(key)
            del self._mine[key]

    def close(self) -> None:
        for key in list(self._mine):
            self.holder.release_baseline(key)
        self._mine.clear()
