"""HTTP/JSON against a real uvicorn on loopback: tools, roles, proposals, scene, events, bad input."""

from __future__ import annotations

import json
import logging
import threading

import pytest
from live_http import wait_until
from server_fixture import AGENT, OPERATOR, VIEWER, Live, sse_events

import tools
from router import RouterInputError, RouterRuntimeError
from server._http_errors import error_response


def test_health_and_tool_listing(live: Live) -> None:
    with live.client() as c:
        health = c.get("/healthz").json()
        assert {k: health[k] for k in ("ok", "scene_version", "robot_connected")} == {
            "ok": True,
            "scene_version": 2,
            "robot_connected": True,
        }
        assert health["models"]["embeddings"]["state"] == "off"  # this server runs without them
        assert health["models"]["asr"]["state"] in ("loading", "ready")
        r = c.get("/v1/tools")
        assert r.status_code == 401 and r.json()["error"] == "unauthenticated"
        challenge = r.headers["www-authenticate"]
        assert challenge.startswith("Bearer ")
        assert f'resource_metadata="{live.url}/.well-known/oauth-protected-resource"' in challenge
        assert c.get("/v1/tools", headers={"Authorization": "Bearer nope"}).status_code == 401
        listed = c.get("/v1/tools", headers=VIEWER).json()
    assert [t["name"] for t in listed] == list(tools.get_registry())
    nav = next(t for t in listed if t["name"] == "navigate_to")
    assert nav["annotations"]["needs_confirmation"] and nav["kind"] == "robot"
    assert nav["input_schema"] == tools.get_registry()["navigate_to"].input_schema()


def test_tool_calls_and_roles(live: Live) -> None:
    with live.client(VIEWER) as viewer, live.client(AGENT) as agent:
        r = viewer.post("/v1/tools/list_objects", json={"label": "chair"})
        assert r.status_code == 200 and [o["id"] for o in r.json()["objects"]] == [3, 4]
        r = viewer.post("/v1/tools/remember", json={"text": "x", "object_id": 1})
        assert r.status_code == 403 and "viewer" in r.json()["message"]
        r = viewer.post("/v1/tools/navigate_to", json={"object_id": 1})
        assert r.status_code == 403
        r = agent.post("/v1/tools/describe_object", json={"object_id": 9})
        assert r.json()["ref"] == {
            "requested_id": 9,
            "resolved_id": 3,
            "via_merge": True,
            "scene_version": 2,
            "chain": [9, 3],
        }
        r = agent.post("/v1/tools/scene_summary")  # no body = no arguments
        assert r.status_code == 200 and r.json()["active_objects"] == 8


def test_proposal_accept_is_operator_only_and_sends_one_goal(live: Live) -> None:
    with live.client(AGENT) as agent, live.client(OPERATOR) as op, live.client(VIEWER) as viewer:
        p = agent.post("/v1/tools/navigate_to", json={"object_id": 1}).json()
        assert p["requires_confirmation"] and p["proposal"]["status"] == "pending"
        pid = p["proposal"]["proposal_id"]
        r = agent.post(f"/v1/proposals/{pid}/accept")
        assert r.status_code == 403 and "operator" in r.json()["message"]
        assert viewer.post(f"/v1/proposals/{pid}/decline").status_code == 403
        assert live.ctx.robot.missions() == []
        r = op.post(f"/v1/proposals/{pid}/accept")
        assert r.status_code == 200 and r.json()["status"] == "executed"
        r2 = op.post(f"/v1/proposals/{pid}/accept")
        assert r2.json()["status"] == "duplicate"
        assert len(live.ctx.robot.missions()) == 1
        p2 = agent.post("/v1/tools/start_mission", json={"mission": "approach", "target_ids": [5]}).json()
        r = op.post(f"/v1/proposals/{p2['proposal']['proposal_id']}/decline")
        assert r.json()["status"] == "declined"
        assert op.post("/v1/proposals/p999/accept").status_code == 404
        assert agent.get(f"/v1/proposals/{pid}").json()["status"] == "accepted"
        assert agent.post("/v1/tools/mission_status").json()["missions"][0]["status"] == "accepted"
        assert agent.post("/v1/tools/cancel_mission").json()["cancelled"] == ["m1"]


def test_scene_endpoints(live: Live) -> None:
    with live.client(VIEWER) as c:
        s = c.get("/v1/scene").json()
        assert s["version"] == 2 and s["robot"]["position"][:2] == [6.0, 1.0]
        assert c.get("/v1/scene", params={"version": 1}).json()["version"] == 1
        r = c.get("/v1/scene", params={"version": 7})
        assert r.status_code == 404 and r.json()["field"] == "version"
        assert c.get("/v1/scene", params={"version": "x"}).status_code == 422
        o = c.get("/v1/scene/objects/9").json()
        assert o["ref"]["resolved_id"] == 3 and o["object"]["label"] == "chair"
        assert c.get("/v1/scene/objects/9", params={"version": 1}).json()["ref"]["via_merge"] is False
        assert c.get("/v1/scene/objects/999").status_code == 404
        assert c.get("/v1/scene/objects/10").status_code == 409


def test_bad_input_is_typed_and_executes_nothing(live: Live) -> None:
    with live.client(AGENT) as c:
        r = c.post("/v1/tools/fly")
        assert r.status_code == 404 and r.json()["error"] == "unknown_tool"
        r = c.post("/v1/tools/navigate_to", json={"object_id": "one", "speed": 9})
        assert r.status_code == 422
        fields = {i["field"] for i in r.json()["issues"]}
        assert fields == {"object_id", "speed"}
        r = c.post("/v1/tools/navigate_to", json={"point": [30.0, 1.0, 0.0]})
        assert r.status_code == 422 and r.json()["error"] == "out_of_bounds" and r.json()["field"] == "point"
        r = c.post("/v1/tools/navigate_to", json={"object_id": 10})
        assert r.status_code == 409 and r.json()["error"] == "unresolvable_object"
        r = c.post(
            "/v1/tools/navigate_to", content=b"{not json", headers={"Content-Type": "application/json"}
        )
        assert r.status_code == 400 and r.json()["field"] == "body"
        r = c.post("/v1/tools/navigate_to", json=[1, 2])
        assert r.status_code == 422
        big = json.dumps({"text": "x" * 200_000, "object_id": 1})
        r = c.post("/v1/tools/remember", content=big, headers={"Content-Type": "application/json"})
        assert r.status_code == 413 and r.json()["error"] == "payload_too_large"
        r = c.post("/v1/tools/answer_visual_question", json={"question": "what colour?"})
        assert r.status_code == 503 and r.json()["error"] == "vlm_not_configured"
    assert live.ctx.proposals.list() == [] and live.ctx.store.recall() == []


def test_session_state_is_the_owners_and_streamed_as_events(live: Live) -> None:
    """A session is the token's that opened it: its owner reads it, another token gets a 403, and the
    operator's event stream (which sees every session) carries its highlights and proposals."""
    got: list[dict[str, object]] = []

    def listen() -> None:
        with (
            live.client(OPERATOR) as c,
            c.stream("GET", "/v1/events", params={"session_id": "vr", "limit": 2}) as r,
        ):
            opened.set()  # the answer's headers are back: the server has subscribed this stream
            for event, data in sse_events(r.iter_lines()):  # each as it arrives (others poll got)
                got.append({"event": event, **data})

    opened = threading.Event()
    th = threading.Thread(target=listen)
    th.start()
    assert opened.wait(10)
    with (
        live.client({**AGENT, "X-Session-Id": "vr"}) as a,
        live.client({**VIEWER, "X-Session-Id": "vr"}) as b,
    ):
        a.post("/v1/tools/highlight_objects", json={"mode": "set", "object_ids": [1, 2]})
        assert a.get("/v1/sessions/vr").json()["highlights"] == [1, 2]
        r = b.get("/v1/sessions/vr")
        assert r.status_code == 403 and r.json()["field"] == "session_id"
        assert b.get("/v1/sessions/other").status_code == 404  # nobody opened it; reads open nothing
        a.post("/v1/tools/navigate_to", json={"object_id": 5})
    th.join(10)
    assert [g["event"] for g in got] == ["highlights", "proposal"]
    assert got[0]["data"] == {"object_ids": [1, 2], "scene_version": 2}
    assert got[1]["session_id"] == "vr"


def test_openapi_has_every_tool_with_its_schema(live: Live) -> None:
    with live.client() as c:
        spec = c.get("/openapi.json").json()
        assert c.get("/docs").status_code == 200
    paths = spec["paths"]
    for name in tools.get_registry():
        op = paths[f"/v1/tools/{name}"]["post"]
        assert "requestBody" in op and "200" in op["responses"]
    assert "Box" in spec["components"]["schemas"]


def test_scene_versions_and_mission_updates_are_streamed(live: Live) -> None:
    from scene_fixture import scene

    got: list[tuple[str, dict[str, object]]] = []

    def listen() -> None:
        with live.client(OPERATOR) as c, c.stream("GET", "/v1/events", params={"limit": 6}) as r:
            opened.set()
            for item in sse_events(r.iter_lines()):  # each as it arrives (others poll got)
                got.append(item)

    def announced(version: int) -> bool:
        return any(
            e.type == "scene_version" and e.data.get("version") == version for e in live.ctx.events.since(0)
        )

    wait_until(lambda: announced(2))  # the server's timer announced version 2 before the stream opens
    opened = threading.Event()
    th = threading.Thread(target=listen)
    th.start()
    assert opened.wait(10)
    live.ctx.store.publish(scene(3))  # the mapper publishes
    wait_until(lambda: any(k == "scene_version" for k, _ in got))  # the timer polled and announced it
    with live.client(AGENT) as agent, live.client(OPERATOR) as op:
        pid = agent.post("/v1/tools/navigate_to", json={"object_id": 1}).json()["proposal"]["proposal_id"]
        assert op.post(f"/v1/proposals/{pid}/accept").json()["status"] == "executed"
    th.join(10)
    kinds = [k for k, _ in got]
    assert kinds[0] == "scene_version" and got[0][1]["data"] == {"scene_id": "default", "version": 3}
    assert "proposal" in kinds and "mission" in kinds
    mission = next(d for k, d in got if k == "mission")
    assert mission["data"]["status"] == "accepted"  # type: ignore[index]


def test_errors_map_by_type_and_a_router_fault_is_a_logged_500(
    live: Live, caplog: pytest.LogCaptureFixture
) -> None:
    """The server used to match the router's errors on a class-name string and answer every other
    router error, a developer fault included, with 400."""
    with live.client(OPERATOR) as c:
        r = c.post("/v1/proposals/p999/accept")
        assert (
            r.status_code == 404
            and r.json()["error"] == "unknown_proposal"
            and r.json()["field"] == "proposal_id"
        )
    with caplog.at_level(logging.ERROR, logger="server"):
        resp = error_response(RouterRuntimeError("the prompt file is missing", field="prompt_version"))
    assert resp is not None and resp.status_code == 500
    assert json.loads(bytes(resp.body))["error"] == "router_runtime_error"
    assert any(rec.exc_info and rec.exc_info[0] is RouterRuntimeError for rec in caplog.records)
    bad = error_response(RouterInputError("the ray direction is zero", field="ray.direction"))
    assert bad is not None and bad.status_code == 400
    assert json.loads(bytes(bad.body))["field"] == "ray.direction"
    assert error_response(ValueError("not ours")) is None
