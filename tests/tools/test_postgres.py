"""The tools on the real PostgreSQL store (merge lineage, memory, proposals) - same facts as SQLite."""

from __future__ import annotations

import pytest
from scene_fixture import FAST, publish

from scene_model import open_store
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
