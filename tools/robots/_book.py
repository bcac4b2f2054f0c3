"""``GoalBook``: the bookkeeping every adapter shares (the simulator, ROS 2, VDA 5050): the state of
each goal it sent, the queue of ``GoalUpdate`` the gateway drains, the counters of ``stats()``,
the typed no-op answers to a cancel of an unknown or finished goal, and the ``connection_lost``
sweep over the goals still open when the robot goes silent."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable

from ._protocol import (
    TERMINAL_STATES,
    AdapterStats,
    CancelResult,
    FramedPose,
    GoalState,
    GoalUpdate,
    NavGoal,
    SubmitResult,
)


class GoalBook:
    """Goal states, the update queue and the counters; subclasses hold ``_lock`` while they write."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._queue: list[GoalUpdate] = []
        self._stats = AdapterStats()
        self._states: dict[str, GoalState] = {}
        self._pose: FramedPose | None = None

    def stats(self) -> AdapterStats:
        with self._lock:
            return self._stats.model_copy()

    def tick(self, now: float) -> None:
        return None

    def drain(self) -> list[GoalUpdate]:
        """The updates since the last drain (after ``_sweep``: an adapter's own timeouts)."""
        with self._lock:
            self._sweep()
            out, self._queue = self._queue, []
            return out

    def _sweep(self) -> None:
        return None

    def _finished(self, goal_id: str) -> bool:
        st = self._states.get(goal_id)
        return st is not None and st in TERMINAL_STATES

    def _push(self, goal_id: str, state: GoalState, message: str) -> None:
        self._states[goal_id] = state
        self._queue.append(
            GoalUpdate(goal_id=goal_id, state=state, stamp=time.monotonic(), pose=self._pose, message=message)
        )

    def _refuse_submit(self, goal: NavGoal, who: str, map_frame: str) -> SubmitResult | None:
        """Count the submit; a rejection when the robot is not connected or the goal is in another
        frame than the robot's map, else None (the adapter sends it)."""
        self._stats.submitted += 1
        reason = None
        if not self.connected():
            reason = f"the {who} is not connected"
        elif goal.frame_id != map_frame:
            reason = f"goal frame {goal.frame_id!r} is not the {who}'s map frame {map_frame!r}"
        if reason is None:
            return None
        self._stats.rejected += 1
        return SubmitResult(goal_id=goal.goal_id, accepted=False, reason=reason)

    def connected(self) -> bool:
        raise NotImplementedError

    def _cancel_noop(self, goal_id: str, known: bool, what: str) -> CancelResult | None:
        """Count the cancel; the typed no-op for a goal this host never sent or one already
        finished, else None (the adapter cancels it)."""
        self._stats.cancels += 1
        if not known:
            self._stats.cancel_noops += 1
            return CancelResult(
                goal_id=goal_id, outcome="unknown_goal", message=f"this host sent no such {what}"
            )
        st = self._states.get(goal_id)
        if st is not None and st in TERMINAL_STATES:
            self._stats.cancel_noops += 1
            return CancelResult(goal_id=goal_id, outcome="already_finished", message=f"{what} is {st.value}")
        return None

    def _lose(self, goal_ids: Iterable[str], message: str) -> list[str]:
        """Mark every open goal of ``goal_ids`` ``connection_lost``; returns those it marked."""
        lost = [gid for gid in goal_ids if not self._finished(gid)]
        for gid in lost:
            self._push(gid, GoalState.CONNECTION_LOST, message)
        return lost
