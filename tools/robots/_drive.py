"""A planar differential-drive model shared by the simulated adapter and the robot peers: turn to
face the next point (at most ``max_turn_rps``), drive to it (at most ``max_speed_mps``), and at the
end turn to the goal's yaw. ``step(dt)`` integrates ``dt`` seconds exactly (no overshoot)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .._robot import wrap_angle as wrap


@dataclass
class DriveModel:
    x: float
    y: float
    yaw: float
    max_speed_mps: float = 0.40
    max_turn_rps: float = 0.45
    points: list[tuple[float, float]] = field(default_factory=list)
    final_yaw: float | None = None
    travelled_m: float = 0.0
    trail: list[tuple[float, float]] = field(default_factory=list)
    max_observed_speed: float = 0.0  # the fastest straight step and turn integrated (tests check limits)
    max_observed_turn: float = 0.0
    _phase: str = "idle"

    def follow(self, points: list[tuple[float, float]], final_yaw: float | None) -> None:
        """Drive through ``points`` (the last one is the goal), then turn to ``final_yaw``."""
        self.points = list(points)
        self.final_yaw = final_yaw
        self._phase = "face" if self.points else ("align" if final_yaw is not None else "idle")

    def stop(self) -> None:
        self.points = []
        self.final_yaw = None
        self._phase = "idle"

    @property
    def busy(self) -> bool:
        return self._phase != "idle"

    def remaining_m(self) -> float:
        d, cx, cy = 0.0, self.x, self.y
        for px, py in self.points:
            d += math.hypot(px - cx, py - cy)
            cx, cy = px, py
        return d

    def step(self, dt: float) -> bool:
        """Integrate ``dt`` seconds; True when the goal was reached during this step."""
        was_busy = self.busy
        budget = dt
        while budget > 1e-12 and self._phase != "idle":
            if self._phase == "face":
                px, py = self.points[0]
                dist = math.hypot(px - self.x, py - self.y)
                if dist < 1e-9:
                    self.points.pop(0)
                    self._next()
                    continue
                budget = self._turn(math.atan2(py - self.y, px - self.x), budget)
                if budget > 0:
                    self._phase = "drive"
            elif self._phase == "drive":
                px, py = self.points[0]
                dist = math.hypot(px - self.x, py - self.y)
                step = min(dist, self.max_speed_mps * budget)
                used = step / self.max_speed_mps
                if used > 0:
                    self.max_observed_speed = max(self.max_observed_speed, step / used)
                budget -= used
                if step >= dist - 1e-12:
                    self.x, self.y = px, py
                    self.points.pop(0)
                    self._next()
                else:
                    self.x += (px - self.x) * step / dist
                    self.y += (py - self.y) * step / dist
                self.travelled_m += step
                self.trail.append((self.x, self.y))
            else:  # align
                assert self.final_yaw is not None
                budget = self._turn(self.final_yaw, budget)
                if budget > 0 or abs(wrap(self.final_yaw - self.yaw)) < 1e-9:
                    self._phase = "idle"
        return was_busy and not self.busy

    def _next(self) -> None:
        if self.points:
            self._phase = "face"
        elif self.final_yaw is not None:
            self._phase = "align"
        else:
            self._phase = "idle"

    def _turn(self, target: float, budget: float) -> float:
        delta = wrap(target - self.yaw)
        need = abs(delta) / self.max_turn_rps
        if need <= budget:
            if need > 0:
                self.max_observed_turn = max(self.max_observed_turn, abs(delta) / need)
            self.yaw = wrap(target)
            return budget - need
        self.max_observed_turn = max(self.max_observed_turn, self.max_turn_rps)
        self.yaw = wrap(self.yaw + math.copysign(self.max_turn_rps * budget, delta))
        return 0.0
