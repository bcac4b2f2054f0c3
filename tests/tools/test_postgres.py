"""The tools on the real PostgreSQL store (merge lineage, memory, proposals) - same facts as SQLite."""

from __future__ import annotations

import pytest
from scene_fixture import FAST, publish

from scene_model import AgentStateStore, open_store
from tools import ToolContext, UnresolvableObjectError, execute


@pytest.mark.postgres
def test_tools_on_postgres(pg_url: str) -> None:
    store = open_store(pg_url)
    try:
        publish(store, 2)
        ctx = ToolContext(store, FAST)
        r = execute(ctx, "describe_object", {"object_id": 9})
        assert r.ref.resolved_id == 3 and r.ref.via_merge  # type: ignore[attr-defined]
        with pytest.raises(UnresolvableObjectError):
            execute(ctx, "describe_object", {"object_id": 10})
        execute(ctx, "remember", {"text": "charging dock", "point": [7.0, 0.5, 0.0], "place": "dock"})
        assert execute(ToolContext(store, FAST), "recall", {"place": "dock"}).memories  # type: ignore[attr-defined]
        on = execute(ctx, "spatial_query", {"relation": "on", "target_id": 1})
        assert [h.object.id for h in on.results] == [2]  # type: ignore[attr-defined]
        p = execute(ctx, "navigate_to", {"place": "dock"}).proposal  # type: ignore[attr-defined]
        ctx.proposals.mark(p.proposal_id, "accepted")
        assert ctx.execute_proposal(p.proposal_id).status == "accepted"
    finally:
        store.close()


def test_a_session_cached_by_one_worker_sees_what_another_wrote(pg_url: str) -> None:
    """Old code: each process kept its copy of a session once loaded, so on two workers the dialogue
    each saw (and wrote back) lost the other's turns. Now a cached session is checked against the
    stored ``row_version`` and reloaded when another process wrote it."""
    store = open_store(pg_url)
    publish(store, 1)
    a = ToolContext(store, FAST, state=AgentStateStore(pg_url))
    b = ToolContext(open_store(pg_url), FAST, state=AgentStateStore(pg_url))
    try:
        execute(a, "scene_summary", {}, "s1")
        execute(b, "list_objects", {}, "s1")
        execute(a, "quality_report", {}, "s1")
        tools = [t.tool for t in b.session("s1").history if t.tool]
        assert tools == ["scene_summary", "list_objects", "quality_report"], tools
    finally:
        for c in (a, b):
            c.close_state()
            c.store.close()
