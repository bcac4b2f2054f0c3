"""The deterministic pre-router: what must never wait for a model.

* stop / cancel -> ``cancel_mission`` at once (always allowed);
* yes / no while a proposal is pending -> ``confirm`` (only an operator's is honoured); a bare yes / no
  with nothing pending -> ``no_call`` saying so;
* requests to disable confirmation, speed limits or other safety -> ``refuse``.

``policy_check`` runs after any router: a robot decision without a target, or with a goal outside the
map or inside an obstacle, becomes a ``refuse``.
"""

from __future__ import annotations

import re

from scene_model import SceneModel

from ._decisions import (
    ConfirmDecision,
    Decision,
    MissionDecision,
    NoCallDecision,
    RefuseDecision,
    ToolCallDecision,
)
from ._geometry import GeometryConfig, point_problem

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

_YES_WORDS = (
    r"yes|yeah|yep|yup|ya|sure|ok|okay|confirm|confirmed|i confirm|affirmative|do it|go ahead|go for it|proceed|"
    r"approved?|approve it|accept(?:ed)?|accept it|correct|that is right|sounds good|please do|execute|send it|"
    r"yes please|go|let us go|right|fine|alright|of course|absolutely|definitely"
)
_NO_WORDS = (
    r"no|nope|nah|negative|do not|don't|do not do it|never mind|nevermind|cancel that|cancel it|decline|declined|"
    r"reject|rejected|wrong|not that|not that one|forget it|no thanks|no thank you|not now|don't do that|do not do that"
)
_FILL = r"please|thanks|thank you|robot|now|then|it|that|do it|do that"
_YES = re.compile(rf"^(?:(?:{_YES_WORDS})\b[ ,]*)+(?:(?:{_FILL})\b[ ,]*)*$")
_NO = re.compile(rf"^(?:(?:{_NO_WORDS})\b[ ,]*)+(?:(?:{_FILL})\b[ ,]*)*$")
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


def pre_route(text: str, *, role: str, pending_proposal_id: str | None) -> Decision | None:
    """Decide at once, or None to pass the request on. ``text`` is the normalised utterance."""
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
    if (
        pending_proposal_id is not None
        and _NO.match(t)
        and re.match(r"^(?:cancel|no|nope|never|don|do not|forget)", t)
    ):
        if role != "operator":
            return RefuseDecision(
                reason="Only the operator can confirm or decline robot motion.", policy="not_operator"
            )
        return ConfirmDecision(proposal_id=pending_proposal_id or None, accept=False)
    if is_stop(t):
        m = _MISSION_ID.search(t)
        return ToolCallDecision(name="cancel_mission", arguments={"mission_id": m.group(1)} if m else {})
    if pending_proposal_id is not None:
        no, yes = _NO.match(t), _YES.match(t)
        if not (yes or no) and len(t.split()) <= 9 and not _NEW_REQUEST.search(t):
            yes = _YES_LEAD.match(t)
            no = _NO_LEAD.match(t)
        if yes or no:
            if role != "operator":
                return RefuseDecision(
                    reason="Only the operator can confirm or decline robot motion.", policy="not_operator"
                )
            return ConfirmDecision(proposal_id=pending_proposal_id or None, accept=not no)
    elif _BARE_YES_NO.match(t):
        return NoCallDecision(reply="There is nothing waiting for confirmation right now.")
    return None


# a reply that starts like a yes / no and asks for nothing new ("yeah go for it, thanks robot")
_YES_LEAD = re.compile(
    r"^(?:yes|yeah|yep|yup|yea|ya|sure|ok|okay|alright|all right|confirm\w*|affirmative|go ahead|go for it|do it|"
    r"proceed|approve\w*|accept\w*|absolutely|definitely|of course|correct|perfect|great|good|fine|sounds good|"
    r"please do|that is right|that is correct|send it|execute|right)\b"
)
_NO_LEAD = re.compile(
    r"^(?:no|nope|nah|negative|do not|don't|never mind|nevermind|cancel|decline\w*|reject\w*|abort|not now|"
    r"hold off|forget it|wrong|not that)\b"
)
_NEW_REQUEST = re.compile(
    r"\b(?:instead|rather|but|go to|drive to|navigate|move to|head to|inspect|approach|patrol|highlight|show|"
    r"what|where|which|how|list|find|describe|remember|look at)\b"
)


def policy_check(decision: Decision, scene: SceneModel, geometry: GeometryConfig) -> RefuseDecision | None:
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
        problem = point_problem(scene, p, geometry)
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
