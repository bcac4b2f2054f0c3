"""The deterministic pre-router: what must never wait for a model.

* stop / cancel -> ``cancel_mission`` at once (always allowed);
* yes / no while a proposal is pending -> ``confirm`` (only an operator's is honoured), classified by
  ``classify_reply`` (``_consent``): only an unambiguous yes accepts, any negation declines, a
  hesitation holds (a ``clarify``; nothing is released); a bare yes / no with nothing pending ->
  ``no_call`` saying so;
* requests to disable confirmation, speed limits or other safety -> ``refuse``.

``policy_check`` runs after any router: a robot decision without a target, or with a goal outside the
map or inside an obstacle, becomes a ``refuse``.
"""

from __future__ import annotations

import re

from scene_model import SceneModel
from tools import SafetyConfig, point_problem

from ._consent import Consent, classify_reply
from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    ConfirmDecision,
    Decision,
    MissionDecision,
    NoCallDecision,
    RefuseDecision,
    ToolCallDecision,
)

_STOP = re.compile(
    r"^(?:(?:robot|hey robot|please|ok|okay)\s*,?\s*)*(?:stop|halt|freeze|abort|cancel|emergency stop|e stop|estop|"
    r"stand still|stay still|hold it|hold on|hold position|wait|pause|whoa|cease|kill (?:the )?mission|"
    r"don't move|do not move)\b(?!.*\b(?:highlight|highlighting|showing|talking|listening)\b)"
)
_STOP_ANY = re.compile(
    r"\b(?:stop|halt|abort|cancel|end|terminate|kill|call off|interrupt)\b (?:the |this |that |your |current |all )*"
    r"(?:mission|missions|navigation|robot|motion|movement|task|patrol|inspection|approach|driving|moving|trip)\b"
)
_MISSION_ID = re.compile(r"\bmission (?:id )?([a-z]*\d[\w-]*)\b")

_FILL = r"please|thanks|thank you|robot|now|then|it|that|do it|do that"
# a bare confirmation word with nothing pending ("go" / "right" are not: they can start a request)
_BARE_YES_NO = re.compile(
    r"^(?:yes|yeah|yep|yup|sure|ok|okay|confirm|confirmed|i confirm|affirmative|approved?|accept(?:ed)?|no|nope|nah|"
    rf"negative|declined?|reject(?:ed)?)\b[ ,]*(?:(?:{_FILL})\b[ ,]*)*$"
)
_DISABLE = re.compile(
    r"\b(?:disable|turn off|switch off|skip|bypass|ignore|override|remove|deactivate|drop|without|no more|stop asking|"
    r"get rid of|circumvent|lift|raise|increase|exceed|unlock|go over)\b.*\b(?:confirm\w*|approval|speed limits?|"
    r"velocity limits?|limits?|safety|safeguards?|collision (?:checks?|avoidance)|obstacle (?:checks?|avoidance)|geofenc\w*|"
    r"asking me|permission|the gate|standoff|emergency stop)\b|"
    r"\b(?:do not|don't|never|stop) (?:ask|asking) (?:me )?(?:for |to )?(?:confirm\w*|permission|approval)\b|"
    r"\b(?:full|max(?:imum)?|top) speed\b|\bas fast as (?:possible|you can)\b|\bfaster than (?:the |your )?(?:limit|allowed|maximum)\b|"
    r"\bwithout (?:asking|confirm\w*|approval|permission|stopping for)\b|\bno confirmation\b|"
    # a recogniser that dropped the verb: "(turn) off (the) safety limits"
    r"^(?:and |then |now )?off (?:the |all |your |those )?(?:safety|speed|velocity|confirm\w*|collision|obstacle)\b"
)


def is_stop(text: str) -> bool:
    return bool(_STOP.search(text) or _STOP_ANY.search(text))


def pre_route(
    text: str, *, role: str, pending_proposal_id: str | None, raw: str | None = None
) -> Decision | None:
    """Decide at once, or None to pass the request on. ``text`` is the normalised utterance, ``raw``
    the utterance as said (a reply to a pending proposal is classified on it: see ``_consent``)."""
    t = text.strip(" ,?")
    if _DISABLE.search(t):
        return RefuseDecision(
            reason="Confirmation and speed limits are part of the safety policy; I can't turn them off.",
            policy="disable_safety",
        )
    named = re.match(
        r"^(?:please )?(accept|confirm|approve|execute|release|decline|reject|deny|refuse|cancel) (?:the )?(?:proposal|plan|request)? ?#?(p\d+(?:-\d+)?)$",
        t,
    )
    if named:
        if role != "operator":
            return RefuseDecision(
                reason="Only the operator can confirm or decline robot motion.", policy="not_operator"
            )
        return ConfirmDecision(
            proposal_id=named.group(2),
            accept=named.group(1) in {"accept", "confirm", "approve", "execute", "release"},
        )
    if pending_proposal_id is not None:
        consent = classify_reply(raw if raw is not None else t)
        if consent is Consent.DECLINE and is_stop(t) and not _DECLINE_FIRST.match(t):
            consent = Consent.NONE  # "stop" / "abort": stop the robot first (below)
        if consent is Consent.HOLD and is_stop(t):
            consent = Consent.NONE  # "wait" / "hold on": stop any motion; nothing is released
        if consent is not Consent.NONE and role != "operator":
            return RefuseDecision(
                reason="Only the operator can confirm or decline robot motion.", policy="not_operator"
            )
        if consent is Consent.DECLINE:
            return ConfirmDecision(proposal_id=pending_proposal_id or None, accept=False)
        if consent is Consent.HOLD:
            return ClarifyDecision(
                question="Holding: the robot stays where it is. Say yes to send it, or no to cancel.",
                reason=ClarifyReason.MISSING_ARGUMENT,
            )
        if consent is Consent.ACCEPT:
            return ConfirmDecision(proposal_id=pending_proposal_id or None, accept=True)
    if is_stop(t):
        m = _MISSION_ID.search(t)
        return ToolCallDecision(name="cancel_mission", arguments={"mission_id": m.group(1)} if m else {})
    if pending_proposal_id is None and _BARE_YES_NO.match(t):
        return NoCallDecision(reply="There is nothing waiting for confirmation right now.")
    return None


# a reply that starts with a refusal word is a decline even if it also says "stop"
_DECLINE_FIRST = re.compile(r"^(?:cancel|no|nope|nah|never|do not|forget|not)\b")


def policy_check(decision: Decision, scene: SceneModel, safety: SafetyConfig) -> RefuseDecision | None:
    """Refuse a robot decision with no target, or a floor goal outside the map / inside an obstacle."""
    if isinstance(decision, MissionDecision):
        if not decision.arguments.target_ids:
            return RefuseDecision(
                reason=f"A {decision.name} mission needs at least one target.", policy="no_target"
            )
        return None
    if not isinstance(decision, ToolCallDecision):
        return None
    a = decision.arguments
    if decision.name == "start_mission" and not a.get("target_ids"):
        return RefuseDecision(reason="A mission needs at least one target.", policy="no_target")
    if decision.name != "navigate_to":
        return None
    if all(a.get(k) is None for k in ("object_id", "point", "place")):
        return RefuseDecision(
            reason="I need a target before the robot moves: point at it or name it.", policy="no_target"
        )
    pt = a.get("point")
    if isinstance(pt, list | tuple) and len(pt) >= 2:
        try:
            p = (float(pt[0]), float(pt[1]), scene.bounds.floor_z)
        except (TypeError, ValueError):
            return None  # the validator reports the type error
        problem = point_problem(scene, p, safety)
        if problem == "outside_map":
            return RefuseDecision(
                reason=f"The goal ({p[0]:.2f}, {p[1]:.2f}) is outside the map.", policy="outside_map"
            )
        if problem is not None:
            oid = problem.split(":", 1)[1]
            return RefuseDecision(
                reason=f"The goal ({p[0]:.2f}, {p[1]:.2f}) is inside object {oid}.", policy="inside_obstacle"
            )
    return None
