"""``cogreal ask "..."``: route one utterance offline (same path as POST /v1/ptt) and print the result.

cogreal ask "go to the second chair from the left" --db sqlite:///cogreal.db
cogreal ask "what is this?" --ray 4,0.5,1.6,2,2.5,-1.15 --scene-json scene.json
cogreal ask "inspect the sofa" --confirm          # also accept the proposal as the operator
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from ._agent import Agent
from ._config import RouterConfig
from ._errors import RouterError
from ._grounding import Grounding, Ray
from ._inputs import RouterInput
from ._router import Router


def _ray(text: str) -> Ray:
    parts = [float(p) for p in text.split(",") if p.strip()]
    if len(parts) != 6:
        raise argparse.ArgumentTypeError("--ray needs six numbers: ox,oy,oz,dx,dy,dz")
    return Ray(origin=(parts[0], parts[1], parts[2]), direction=(parts[3], parts[4], parts[5]))


def _ids(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(p) for p in text.split(",") if p.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError("--select needs comma-separated object ids") from exc


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("utterance", help="what the operator says")
    parser.add_argument("--ray", type=_ray, help="controller ray in the map frame: ox,oy,oz,dx,dy,dz")
    parser.add_argument("--select", type=_ids, default=(), help="selected object ids: 3,5")
    parser.add_argument("--db", default="sqlite:///cogreal.db", help="Scene Model store URL")
    parser.add_argument("--scene-id", default="default", help="scene id in the store (--db)")
    parser.add_argument("--scene-json", type=Path, help="route against this Scene Model JSON file instead")
    parser.add_argument(
        "--mode", choices=["rules", "llm"], help="router mode (default: COGREAL_ROUTER_MODE or rules)"
    )
    parser.add_argument("--role", choices=["operator", "agent", "viewer"], default="operator")
    parser.add_argument("--session", default="cli")
    parser.add_argument(
        "--confirm", action="store_true", help="accept the resulting proposal as the operator"
    )
    parser.add_argument(
        "--no-execute", action="store_true", help="only route: print the decision, run nothing"
    )


def run(args: argparse.Namespace) -> int:
    from scene_model import SceneModel, SceneModelError, open_store
    from tools import ToolConfig, ToolContext

    config = RouterConfig.from_env()
    if args.mode:
        config = config.model_copy(update={"mode": args.mode})
    tmp: tempfile.TemporaryDirectory[str] | None = None
    scene_id: str = args.scene_id
    try:
        if args.scene_json is not None:
            tmp = tempfile.TemporaryDirectory()
            store = open_store(f"sqlite:///{Path(tmp.name) / 'ask.db'}")
            snapshot = SceneModel.model_validate_json(args.scene_json.read_text())
            store.publish(snapshot)
            scene_id = snapshot.scene_id
        else:
            store = open_store(args.db)
            if store.latest_version(scene_id) is None:
                print(
                    f"error: nothing has been published to {args.db}; run 'cogreal scene' or pass --scene-json",
                    file=sys.stderr,
                )
                return 2
    except (OSError, ValueError, SceneModelError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        ctx = ToolContext(store, ToolConfig(scene_id=scene_id))
        inp = RouterInput(
            scene_id=scene_id,
            utterance=args.utterance,
            grounding=Grounding(ray=args.ray, selected_ids=args.select),
            role=args.role,
            session_id=args.session,
        )
        with Router(config, tools=ctx) as router:
            if args.no_execute:
                res = router.route(inp)
                print(
                    json.dumps(
                        {
                            "decision": res.decision.model_dump(mode="json"),
                            "stage": res.stage,
                            "fallback": res.fallback,
                            "latency_ms": res.latency_ms,
                        },
                        indent=2,
                    )
                )
                return 0
            agent = Agent(router, ctx)
            out = agent.handle(inp)
            doc = {
                "decision": out.decision.model_dump(mode="json"),
                "stage": out.route.stage,
                "fallback": out.route.fallback,
                "reply": out.reply,
                "effect": out.effect.model_dump(mode="json") if out.effect is not None else None,
                "error": out.error,
                "proposal": out.proposal.model_dump(mode="json") if out.proposal else None,
                "latency_ms": out.latency_ms,
            }
            if args.confirm and out.proposal is not None and out.proposal.status == "pending":
                g = agent.gate.accept(out.proposal.proposal_id, role=args.role)
                doc["confirmation"] = g.model_dump(mode="json")
            print(json.dumps(doc, indent=2))
        return 0
    except RouterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        store.close()
        if tmp is not None:
            tmp.cleanup()
