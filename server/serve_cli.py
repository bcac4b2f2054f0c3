"""``cogreal serve``: the HTTP/JSON + MCP tool server on uvicorn."""

from __future__ import annotations

import argparse
import os
import signal
import sys
from typing import TYPE_CHECKING

from ._exposure import DEV_TOKENS, ExposureError, check_exposure, env_tokens

if TYPE_CHECKING:
    from ._settings import ServerSettings


def _reason(exc: Exception) -> str:
    """The message of a settings error (pydantic wraps the validator's in its own report)."""
    from pydantic import ValidationError

    if isinstance(exc, ValidationError):
        return "; ".join(str(e.get("ctx", {}).get("error", e["msg"])) for e in exc.errors())
    return str(exc)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db", default=None, help="store URL (sqlite:///FILE.db or postgresql+psycopg://...)"
    )
    parser.add_argument(
        "--scene",
        default=None,
        help="the scene id to serve (default: the store's only scene, else 'default'); GET /v1/scenes lists them",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="worker processes (PostgreSQL only: they share the store, the gate, the dispatcher and the events)",
    )
    parser.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=None, help="port (default 8765)")
    parser.add_argument(
        "--vlm-url", default=None, help="OpenAI-compatible VLM endpoint for answer_visual_question"
    )
    parser.add_argument("--vlm-model", default=None, help="model name sent to the VLM endpoint")
    parser.add_argument(
        "--no-embeddings", action="store_true", help="find_objects without the MiniLM embeddings"
    )
    parser.add_argument(
        "--ingest-beacon",
        default=None,
        help="the live mapper's ingest beacon (`cogreal map ros2 --ingest-beacon PATH` on this host): the "
        "remote-stereo eyes render between its frames (docs/streaming.md)",
    )
    robot = parser.add_argument_group("robot (docs/robots.md)")
    robot.add_argument(
        "--robot", choices=["sim", "ros2", "vda5050"], default="sim", help="the robot gateway (default sim)"
    )
    robot.add_argument("--ros-domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the Nav2 robot")
    robot.add_argument("--ros-namespace", default="", help="namespace of the Nav2 topics")
    robot.add_argument("--mqtt-host", default="127.0.0.1", help="VDA 5050 broker host")
    robot.add_argument("--mqtt-port", type=int, default=1883, help="VDA 5050 broker port")
    robot.add_argument("--vda-manufacturer", default="cogreal", help="VDA 5050 manufacturer")
    robot.add_argument("--vda-serial", default="agv-1", help="VDA 5050 serialNumber")


def settings_from_args(args: argparse.Namespace) -> ServerSettings:
    from tools import ToolConfig, VLMConfig

    from ._settings import ServerSettings

    base = ServerSettings.from_env()
    over: dict[str, object] = {}
    if args.db:
        over["db_url"] = args.db
    if args.host:
        over["host"] = args.host
    if args.port is not None:
        over["port"] = args.port
    tools_cfg: ToolConfig = base.tools
    vlm = tools_cfg.vlm
    if args.vlm_url or args.vlm_model:
        vlm = VLMConfig(url=args.vlm_url or vlm.url, model=args.vlm_model or vlm.model)
    search = (
        tools_cfg.search.model_copy(update={"embeddings": False}) if args.no_embeddings else tools_cfg.search
    )
    tools_upd: dict[str, object] = {"vlm": vlm, "search": search}
    scene = getattr(args, "scene", None)
    if scene is not None:
        if not 1 <= len(scene) <= 200 or any(ord(c) < 0x20 or ord(c) == 0x7F for c in scene):
            raise ValueError("--scene must be 1 to 200 printable characters")
        tools_upd["scene_id"] = scene
    over["tools"] = tools_cfg.model_copy(update=tools_upd)
    return base.model_copy(update=over)


def run(args: argparse.Namespace) -> int:
    try:  # first, before any heavy import: refuse to expose the public dev tokens
        tokens = env_tokens()
        check_exposure(args.host or "127.0.0.1", dict(DEV_TOKENS) if tokens is None else tokens)
        settings = settings_from_args(args)
        check_exposure(settings.host, settings.tokens)
    except (ExposureError, ValueError, OSError) as exc:
        print(f"cogreal serve: {_reason(exc)}", file=sys.stderr)
        return 2
    workers = int(getattr(args, "workers", 1) or 1)
    try:
        lock = _serving_lock(settings.db_url, workers, getattr(args, "robot", "sim"))
    except ServeRefused as exc:
        print(f"cogreal serve: {exc}", file=sys.stderr)
        return 2
    import uvicorn

    from ._app import create_app
    from .client_static import client_url

    if getattr(args, "scene", None) is None and settings.tools.scene_id == "default":
        settings = _only_scene(settings)
    if workers > 1:
        return _run_workers(settings, workers)

    adapter = None
    if getattr(args, "robot", "sim") != "sim":
        from scene_model import open_store
        from tools import server_context
        from tools.robots._factory import make_adapter, make_gateway

        adapter = make_adapter(
            args.robot,
            ros_domain_id=args.ros_domain_id,
            ros_namespace=args.ros_namespace,
            mqtt_host=args.mqtt_host,
            mqtt_port=args.mqtt_port,
            vda_manufacturer=args.vda_manufacturer,
            vda_serial=args.vda_serial,
        )
        scene_store = open_store(settings.db_url)
        ctx = server_context(
            scene_store, settings.tools, robot=make_gateway(adapter), replay_bytes=settings.event_replay_bytes
        )
        app = create_app(settings, ctx=ctx)
        print(f"cogreal serve: robot over {args.robot} ({adapter.name})")
    else:
        app = create_app(settings)
    if getattr(args, "ingest_beacon", None):
        from .streaming import StereoSettings

        app.state.stereo_settings = StereoSettings(ingest_beacon=args.ingest_beacon)
    print(
        f"cogreal serve: http://{settings.host}:{settings.port} (docs /docs, MCP /mcp), store {settings.db_url}, "
        f"scene {settings.tools.scene_id!r}"
    )
    print(f"  operator client: {client_url(settings.host, settings.port)}")
    try:
        _exit_zero_after_shutdown()
        # the asyncio loop: aiortc (remote stereo) does not run on uvloop
        uvicorn.run(app, host=settings.host, port=settings.port, log_level="warning", loop="asyncio")
    finally:
        if adapter is not None:
            adapter.close()
        del lock  # held until here: the SQLite store's one serving process
    # the app's shutdown has closed the agent state and the store; a model still loading in a
    # background thread (C++: it cannot be interrupted) must not keep the process or abort it
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


class ServeRefused(Exception):
    """A configuration ``cogreal serve`` refuses to start with (the message says why)."""


SETTINGS_ENV = "COGREAL_SERVE_SETTINGS_JSON"


def _serving_lock(db_url: str, workers: int, robot: str) -> object | None:
    """Several workers need PostgreSQL; on a SQLite file this process takes the file's serving lock
    (``flock`` on ``FILE.serve-lock``, held until the process ends, released by the OS even on
    ``kill -9``), so a second ``cogreal serve`` on the same file is refused."""
    from ._serve_lock import SqliteServeLock, SqliteServeLockError

    backend = db_url.split(":", 1)[0].split("+", 1)[0]
    if workers < 1 or workers > 64:
        raise ServeRefused("--workers must be 1 to 64")
    if backend != "postgresql":
        if workers > 1:
            raise ServeRefused(
                f"--workers {workers} needs a PostgreSQL store (--db postgresql+psycopg://...); SQLite "
                "allows one writing server process"
            )
        try:
            return SqliteServeLock.take(db_url)
        except SqliteServeLockError as exc:
            raise ServeRefused(str(exc)) from exc
    if workers > 1 and robot != "sim":
        raise ServeRefused(
            f"--workers {workers} runs the simulated robot only; --robot {robot} needs --workers 1"
        )
    return None


def _run_workers(settings: ServerSettings, workers: int) -> int:
    """``workers`` uvicorn worker processes on one port, each building the app from ``worker_app``."""
    import uvicorn

    os.environ[SETTINGS_ENV] = settings.model_dump_json()
    print(
        f"cogreal serve: {workers} workers on http://{settings.host}:{settings.port}, store {settings.db_url}, "
        f"scene {settings.tools.scene_id!r}"
    )
    sys.stdout.flush()
    uvicorn.run(
        "server.serve_cli:worker_app",
        factory=True,
        host=settings.host,
        port=settings.port,
        workers=workers,
        log_level="warning",
        loop="asyncio",
    )
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def worker_app() -> object:
    """The app of one ``--workers`` process (the settings come from the parent, as JSON)."""
    from ._app import create_app
    from ._settings import ServerSettings

    return create_app(ServerSettings.model_validate_json(os.environ[SETTINGS_ENV]))


def _exit_zero_after_shutdown() -> None:
    """uvicorn stops gracefully on SIGTERM/SIGINT (requests drained, the app's shutdown run: the agent
    state and the store closed) and then re-raises the signal to the handler installed before it;
    with these handlers that re-raise returns, so a clean stop exits 0 instead of dying of the signal."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: None)


def _only_scene(settings: ServerSettings) -> ServerSettings:
    """Serve the store's only scene when there is exactly one (else ``default``)."""
    from scene_model import StoreUnavailableError, open_store

    from .scenes_route import choose_scene

    try:
        store = open_store(settings.db_url)
    except StoreUnavailableError:
        return settings  # create_app reports it
    try:
        sid = choose_scene(store, None, settings.tools.scene_id)
    finally:
        store.close()
    return settings.model_copy(update={"tools": settings.tools.model_copy(update={"scene_id": sid})})
