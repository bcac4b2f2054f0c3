"""``Router``: the one entry point. pre-router -> rules or LLM router -> post-validator.

The router only *decides*; it never executes. Robot-directed decisions are staged by the
``ConfirmationGate`` (see ``router.Agent`` for the end-to-end path used by push-to-talk and the CLI).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from scene_model import SceneModel, SceneStoreAPI, Vec3
from tools import SafetyConfig, ToolContext, ToolError, ToolRuntimeError, execute

from ._config import RouterConfig
from ._consent import Consent, classify_reply
from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    ConfirmDecision,
    Decision,
    ToolCallDecision,
    is_robot_directed,
)
from ._errors import LLMError, RouterInputError, RouterRuntimeError
from ._grounding import ground
from ._inputs import HistoryTurn, RouteResult, RouterInput, Stage, ValidationReport
from ._lexicon import normalize
from ._linking import LabelIndex, Linker, Viewer
from ._prerouter import policy_check, pre_route
from ._referents import Referent
from ._rules import RuleContext, rules_route
from ._validator import PostValidator

if TYPE_CHECKING:
    from ._llm import LLMRouter


def _one_safety(configured: SafetyConfig | None, tools: ToolContext | None) -> SafetyConfig:
    """The router refuses early with the margins the tools re-check with: the same ``SafetyConfig``."""
    if tools is None:
        return configured if configured is not None else SafetyConfig()
    if configured is not None and configured != tools.config.safety:
        raise RouterRuntimeError(
            "RouterConfig.safety differs from the ToolContext's ToolConfig.safety; give one of them"
        )
    return tools.config.safety


class Router:
    """Routes ``RouterInput`` to a ``RouteResult`` against a Scene Model.

    The scene comes from, in order: the ``scene`` argument of ``route``, the tools' ``ToolContext``
    (with the robot's live pose), or the ``store`` (the input's ``scene_version``, else the latest).
    """

    def __init__(
        self,
        config: RouterConfig | None = None,
        *,
        store: SceneStoreAPI | None = None,
        tools: ToolContext | None = None,
        llm: LLMRouter | None = None,
    ) -> None:
        self.config = config if config is not None else RouterConfig()
        self.tools = tools
        self.store = store if store is not None else (tools.store if tools is not None else None)
        self.safety = _one_safety(self.config.safety, tools)
        self.validator = PostValidator(self.safety)
        self._index: tuple[int, LabelIndex] | None = None
        self._llm = llm
        if self._llm is None and self.config.mode == "llm":
            from ._llm import LLMRouter

            self._llm = LLMRouter(self.config.llm)

    def close(self) -> None:
        """Close the LLM client (if any)."""
        if self._llm is not None:
            self._llm.close()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- scene ---------------------------------------------------------------------------------
    def scene_for(self, inp: RouterInput) -> SceneModel:
        if self.tools is not None:
            return self.tools.scene_with_robot()
        if self.store is None:
            raise RouterInputError("the router has no store and no scene was given", field="scene")
        return self.store.latest(inp.scene_id)

    def _label_index(self, scene: SceneModel) -> LabelIndex:
        """One index per object tuple: ``scene_with_robot`` copies share it, a new version does not."""
        key = id(scene.objects)
        if (
            self._index is not None
            and self._index[0] == key
            and self._index[1].scene.objects is scene.objects
        ):
            return self._index[1]
        idx = LabelIndex(scene)
        self._index = (key, idx)
        return idx

    def _places(self) -> list[str]:
        if self.tools is not None:
            return [rec.name for rec in self.tools.places().values() if rec.name]
        if self.store is not None:
            return sorted({r.name for r in self.store.recall() if r.kind.value == "place" and r.name})
        return []

    def _place_points(self) -> dict[str, Vec3]:
        """Named places with a point (a place bound to an object is that object's centroid), by name."""
        recs = (
            list(self.tools.places().values())
            if self.tools is not None
            else [r for r in self.store.recall() if r.kind.value == "place" and r.name]
            if self.store is not None
            else []
        )
        out: dict[str, Vec3] = {}
        for rec in sorted(recs, key=lambda r: r.created_at):
            if rec.name and rec.point is not None:
                out[rec.name.strip().lower()] = rec.point
        return out

    def _operator_viewer(self, inp: RouterInput, scene: SceneModel) -> Viewer | None:
        """The operator's pose as the headset last reported it to the tools (left / right, "me")."""
        if self.tools is None:
            return None
        pose = self.tools.session(inp.session_id, create=False).operator_pose
        if pose is None:
            return None
        return Viewer((pose.x, pose.y, scene.bounds.floor_z), pose.yaw)

    def _semantic(self, phrase: str) -> list[tuple[int, float]]:
        """The tools' find_objects ranking for a phrase the rules could not link (own session, no side effects
        on the operator's history)."""
        assert self.tools is not None
        try:
            res = execute(
                self.tools, "find_objects", {"query": phrase[:200], "limit": 8}, session_id="_router_linking"
            )
        except (ToolError, ToolRuntimeError):
            return []
        data = res.model_dump()
        return [(int(m["object"]["id"]), float(m["score"])) for m in data.get("matches", [])]

    def _pending(self, inp: RouterInput) -> str | None:
        """The proposal a yes / no would answer: the input's, the tools' newest pending one of THIS
        session (never another session's), or "" (pending, id unknown) when the last turn proposed
        robot motion."""
        if inp.pending_proposal_id is not None:
            return inp.pending_proposal_id
        if self.tools is not None:
            items = self.tools.proposals.list(session_id=inp.session_id, status="pending")
            if items:
                return max(items, key=lambda p: p.created_at).proposal_id
            return None
        if inp.history:
            last = inp.history[-1]
            if last.decision is not None and is_robot_directed(last.decision):
                return last.proposal_id or ""
        return None

    def _same_identity(self, scene: SceneModel) -> Callable[[HistoryTurn, int], bool]:
        """Whether an id a history turn referred to still names the object that turn meant: not when
        the map has since given the id to another object (its ``first_seen`` is later than that of the
        object at the turn's version). Without the tools, or for a version no longer stored, the id is
        kept (a robot goal is checked again at the gate)."""
        tools = self.tools
        if tools is None:
            return lambda turn, oid: True

        def same(turn: HistoryTurn, oid: int) -> bool:
            if turn.scene_version is None or turn.scene_version == scene.version:
                return True
            then = tools.first_seen_at(turn.scene_version)
            now = scene.object(oid)
            if then is None or now is None or oid not in then:
                return True
            return now.first_seen <= then[oid]

        return same

    def _mission_ids(self) -> set[str] | None:
        if self.tools is None:
            return None
        return {m.mission_id for m in self.tools.robot.missions()}

    # -- routing -------------------------------------------------------------------------------
    def route(self, inp: RouterInput, scene: SceneModel | None = None) -> RouteResult:
        t0 = time.perf_counter()
        scene = scene if scene is not None else self.scene_for(inp)
        grounded, hit = ground(scene, inp.grounding)
        same = self._same_identity(scene)
        history_ids = _history_ids(inp, self.config.history_turns, self._label_index(scene), same)
        text = normalize(inp.utterance)
        pre = pre_route(text, role=inp.role, pending_proposal_id=self._pending(inp), raw=inp.utterance)
        t_pre = time.perf_counter()
        lat: dict[str, float] = {"pre": (t_pre - t0) * 1000}
        stage: Stage = "pre"
        fallback: str | None = None
        overflow, n_ctx = False, 0
        referents: list[Referent] | None = None
        if pre is not None:
            decision: Decision = pre
        else:
            linker = Linker(
                scene,
                index=self._label_index(scene),
                grounded=grounded,
                history_ids=history_ids,
                history_group=_history_group(inp, self._label_index(scene), same) if inp.history else [],
                viewer=_viewer(inp, scene),
                operator_position=op.position
                if (op := self._operator_viewer(inp, scene)) is not None
                else None,
                semantic=self._semantic if self.tools is not None and self.config.semantic_linking else None,
                places=self._place_points(),
            )
            ctx = RuleContext(
                scene=scene, linker=linker, grounded=grounded, places=self._places(), raw=inp.utterance
            )
            if self._llm is not None and self.config.mode == "llm":
                tool: str | None = None
                if self.config.llm.structured == "tool_choice":
                    guess = rules_route(ctx)  # the rules pick the tool; the model fills its arguments
                    if isinstance(guess, ToolCallDecision):
                        tool = guess.name
                try:
                    out = self._llm.route(
                        inp, scene, grounded=grounded, linker=linker, places=tuple(ctx.places), tool=tool
                    )
                    decision, overflow, n_ctx = out.decision, out.overflow, out.context_objects
                    lat["llm_model"] = out.model_ms
                    lat["llm_overhead"] = out.request_ms - out.model_ms
                    stage = "llm"
                    if decision.kind in ("tool_call", "mission"):
                        # the resolver's reading of the utterance's noun phrases, for the referent check
                        linker.referents.clear()
                        rules_route(ctx)
                        referents = list(linker.referents)
                except LLMError as exc:
                    fallback = f"{type(exc).__name__}: {exc}"
                    decision = rules_route(ctx)
                    stage = "rules"
            else:
                decision = rules_route(ctx)
                stage = "rules"
        if (
            stage == "llm"
            and isinstance(decision, ConfirmDecision)
            and decision.accept
            and classify_reply(inp.utterance) is not Consent.ACCEPT
        ):
            # a model's "accept" needs the operator's unambiguous yes, as the pre-router's does
            decision = ClarifyDecision(
                question="Should I send the robot? Say yes to send it, or no to cancel.",
                reason=ClarifyReason.MISSING_ARGUMENT,
            )
        t_route = time.perf_counter()
        lat["route"] = (t_route - t_pre) * 1000
        report = ValidationReport()
        if self.config.validate_decisions and decision.kind in ("tool_call", "mission"):
            decision, report = self.validator.validate(
                decision,
                scene,
                reference_version=inp.scene_version if inp.scene_version is not None else scene.version,
                mission_ids=self._mission_ids(),
                mission_active=inp.mission_active,
                referents=referents,
            )
        elif decision.kind in ("tool_call", "mission"):
            refuse = policy_check(decision, scene, self.safety)
            if refuse is not None:  # safety policy holds even with validation switched off
                decision = refuse
        lat["validate"] = (time.perf_counter() - t_route) * 1000
        lat["total"] = (time.perf_counter() - t0) * 1000
        return RouteResult(
            decision=decision,
            stage=stage,
            validation=report,
            latency_ms=lat,
            fallback=fallback,
            ray_hit=hit,
            grounded=grounded,
            scene_version=scene.version,
            context_overflow=overflow,
            context_objects=n_ctx,
        )


def _history_ids(
    inp: RouterInput,
    turns: int,
    index: LabelIndex | None = None,
    same: Callable[[HistoryTurn, int], bool] | None = None,
) -> list[int]:
    """Objects the recent turns referred to, the most salient last. A turn that named a class or a search
    ("where is the lamp") refers to that class's objects when it names no id. ``same(turn, id)`` drops an
    id that no longer names the object the turn meant."""
    out: list[int] = []
    for turn in inp.history[-turns:] if turns else ():
        ids = turn.referenced_ids()
        if same is not None:
            ids = [i for i in ids if same(turn, i)]
        if not ids and index is not None and turn.decision is not None and turn.decision.kind == "tool_call":
            args = turn.decision.arguments  # type: ignore[union-attr]
            words = args.get("label") or args.get("query")
            if isinstance(words, str):
                hit = index.match(normalize(words))
                if hit is not None:
                    ids = [o.id for o in index.objects(hit[0])][:20]
        out.extend(reversed(ids))  # the turn's most salient id ends up last
    return out


def _history_group(
    inp: RouterInput, index: LabelIndex, same: Callable[[HistoryTurn, int], bool] | None = None
) -> list[int]:
    """All objects the last turn referred to ("highlight them" after "list the chairs")."""
    last = inp.model_copy(update={"history": inp.history[-1:]})
    return list(reversed(_history_ids(last, 1, index, same)))


def _viewer(inp: RouterInput, scene: SceneModel) -> Viewer | None:
    """The operator's view when a ray gives it (left / right are the headset's), else the robot's."""
    ray = inp.grounding.ray
    if ray is not None and math.hypot(ray.direction[0], ray.direction[1]) > 1e-6:
        return Viewer(ray.origin, math.atan2(ray.direction[1], ray.direction[0]))
    return None
