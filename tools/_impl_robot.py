"""The robot tools. navigate_to and start_mission only create a pending proposal (the exact goal
poses, the scene version, an expiry); the operator's confirmation gate releases it with
``ToolContext.execute_proposal``. cancel_mission acts at once. The goals are planned in
``tools._mission_plan``."""

from __future__ import annotations

from ._args import CancelMissionArgs, NavigateToArgs, StartMissionArgs
from ._mission_plan import plan
from ._registry import ToolKind, tool
from ._results import CancelResult, ProposalResult
from ._scope import CallScope


def _propose(scope: CallScope, tool_name: str, args: NavigateToArgs | StartMissionArgs) -> ProposalResult:
    view = scope.view
    mission, refs, waypoints = plan(scope.ctx, view, tool_name, args)
    merged = [r for r in refs if r.via_merge]
    msg = "; ".join(f"object {r.requested_id} was merged into {r.resolved_id}" for r in merged)
    proposal, superseded = scope.ctx.proposals.create(
        session_id=scope.session_id,
        tool=tool_name,
        arguments=args.model_dump(mode="json"),
        mission=mission,
        targets=refs,
        waypoints=waypoints,
        scene_version=view.version,
        message=msg or "waiting for the operator's confirmation",
    )
    return ProposalResult(proposal=proposal, superseded=superseded)


@tool(ToolKind.ROBOT, NavigateToArgs, ProposalResult, idempotent=False)
def navigate_to(scope: CallScope, a: NavigateToArgs) -> ProposalResult:
    """Propose driving the robot to an object (stopping standoff_m, default 1.2 m, from it on free
    floor, facing it), to a floor point [x, y, z], or to a remembered named place. Nothing moves:
    this returns a pending proposal with the exact goal pose that the operator must accept."""
    return _propose(scope, "navigate_to", a)


@tool(ToolKind.ROBOT, StartMissionArgs, ProposalResult, idempotent=False)
def start_mission(scope: CallScope, a: StartMissionArgs) -> ProposalResult:
    """Propose a mission over target objects: 'approach' (drive to each in turn), 'inspect' (views
    from up to three sides of each), 'reinspect' (closer views, for low-quality objects) or 'patrol'
    (visit each and return). Nothing moves: returns a pending proposal the operator must accept."""
    return _propose(scope, "start_mission", a)


@tool(ToolKind.ROBOT, CancelMissionArgs, CancelResult, idempotent=True)
def cancel_mission(scope: CallScope, a: CancelMissionArgs) -> CancelResult:
    """Stop the robot now: cancel the given mission, or every running mission and every pending
    proposal of this session when no id is given. Always allowed; needs no confirmation."""
    ctx = scope.ctx
    cancelled = ctx.cancel_all(a.mission_id)
    declined: list[str] = []
    if a.mission_id is None:
        for p in ctx.proposals.find(session_id=scope.session_id, status="pending"):
            ctx.proposals.mark(p.proposal_id, "declined", "cancelled by a stop request")
            declined.append(p.proposal_id)
    return CancelResult(cancelled=cancelled, declined_proposals=declined, robot=ctx.dispatcher.status()[0])


TOOLS = (navigate_to, start_mission, cancel_mission)
