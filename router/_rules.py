"""The rules router: a deterministic semantic parser from an utterance to a decision.

Pipeline: normalise -> detect the intent from verb frames (ordered, most specific first) -> fill its
slots (targets via ``Linker``, numbers with units, filters, the viewer) -> a decision, or a
``clarify`` when a target is ambiguous or a slot is missing, or ``no_call`` for small talk.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    Decision,
    NoCallDecision,
    ToolCallDecision,
)
from ._intents_grounded import (
    _camera,
    _category,
    _collision,
    _extreme,
    _measure,
    _near_place,
    _size_question,
)
from ._intents_read import _describe, _find, _list, _quality, _spatial, _summary, _visual
from ._intents_robot import _mission, _navigate, _resume, _turn, two_requests, without_negated_motion
from ._intents_session import _forget, _highlight, _mission_status, _recall, _remember, _show, _viewpoint
from ._lexicon import normalize
from ._rules_base import SMALL_TALK, RuleContext, _query_text, strip_request

_INTENTS: tuple[Callable[[RuleContext], Decision | None], ...] = (
    _collision,
    _forget,
    _recall,
    _remember,
    _mission_status,
    _highlight,
    _mission,
    _turn,
    _resume,
    _quality,
    _camera,
    _viewpoint,
    _summary,
    _near_place,
    _size_question,
    _extreme,
    _category,
    _measure,
    _navigate,
    _describe,
    _show,
    _spatial,
    _visual,
    _list,
    _find,
)


def rules_route(ctx: RuleContext) -> Decision:
    """Parse ``ctx.raw`` into a decision (``ctx.text`` is filled here)."""
    norm = normalize(ctx.raw)
    ctx.text = strip_request(norm)
    if not ctx.text:
        return NoCallDecision(reply="I'm listening.")
    if SMALL_TALK.search(ctx.text) and ctx.linker.index.match(ctx.text) is None:
        return NoCallDecision(reply=_small_talk_reply(ctx.text))
    positive = without_negated_motion(ctx.text)
    if positive is not None:
        if not positive:
            return NoCallDecision(reply="Understood: I won't send the robot there.")
        ctx.text = positive  # "do not go to the sofa, go to the tv": the clause that asks for something
    both = two_requests(ctx.text)
    if both is not None:
        return both
    for intent in _INTENTS:
        d = intent(ctx)
        if d is not None:
            return d
    hit = ctx.linker.index.match(ctx.text)
    if hit is not None:
        res = ctx.linker.resolve(ctx.text)
        if res.single is not None and len(ctx.text.split()) <= 4:
            return ToolCallDecision(name="describe_object", arguments={"object_id": res.single})
        return ToolCallDecision(name="find_objects", arguments={"query": _query_text(hit[1])})
    if re.search(r"\b(?:robot|map|scene|object|objects|mission|camera|view)\b", ctx.text):
        return ClarifyDecision(
            question="I did not understand that. You can ask about objects, the map, or send the robot somewhere.",
            reason=ClarifyReason.NOT_UNDERSTOOD,
        )
    return NoCallDecision(reply=_small_talk_reply(ctx.text))


def _small_talk_reply(text: str) -> str:
    if re.search(r"\b(?:thanks?|thank you|cheers)\b", text):
        return "You're welcome."
    if re.search(r"^(?:hi|hello|hey|good (?:morning|afternoon|evening))\b", text):
        return "Hello. Ask me about the map or send the robot somewhere."
    if re.search(r"\b(?:bye|goodbye|see you)\b", text):
        return "Goodbye."
    return "That's outside what I can help with here: I answer questions about the map and direct the robot."


__all__ = ["RuleContext", "rules_route", "strip_request"]
