"""``cogreal demo``: the main job on the embedded default.

Maps the bundled synthetic living room (or ``--data DIR``, e.g. ../shared/data/icl_livingroom1_micro)
in a background thread, publishing a Scene Model version every ~2 s into a SQLite file; serves the
HTTP/JSON + MCP tool server on that live store; and plays a short scripted conversation through the
rules router (inventory, search, quality, a navigation proposal, the operator's "yes", the robot's
arrival) so a first run shows the whole loop. It keeps serving until ``--duration`` runs out or Ctrl-C.

``--ros2`` feeds the mapper from a robot's ROS 2 topics instead (``--color``, ``--depth``, ``--info``,
``--pose``; see docs/robots.md "Live RGB-D from ROS 2"); the conversation then starts ``--ros2-warmup``
seconds after the first version, while the mapping goes on.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

DEFAULT_SCRIPT = (
    "what objects are in the scene?",
    "find something to sit on",
    "which objects are poorly reconstructed?",
    "highlight the armchairs",
    "send the robot to the nearest armchair",
    "yes",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db", default="sqlite:///var/demo.db", help="store URL (default: a fresh SQLite file)"
    )
    parser.add_argument(
        "--data", default=None, help="a recorded RGB-D dataset directory instead of the bundled scene"
    )
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8765, help="HTTP port (0 = any free port)")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="stop after this many seconds (default: serve until Ctrl-C)",
    )
    parser.add_argument("--fast", action="store_true", help="map as fast as possible instead of in real time")
    parser.add_argument("--frames", type=int, default=None, help="map at most this many frames")
    parser.add_argument("--keep", action="store_true", help="keep an existing SQLite demo file")
    parser.add_argument(
        "--say", action="append", default=None, help="utterance for the scripted conversation (repeat)"
    )
    parser.add_argument("--ros2", action="store_true", help="map a robot's live ROS 2 RGB-D topics")
    parser.add_argument(
        "--ros2-warmup",
        type=float,
        default=20.0,
        help="with --ros2: map this long before the conversation, s",
    )
    from mapper.ros2 import _cli as ros2_cli

    ros2_cli.add_arguments(parser, for_demo=True)


def _fresh_sqlite(url: str, keep: bool) -> None:
    if not url.startswith("sqlite:///"):
        return
    path = Path(url.removeprefix("sqlite:///"))
    path.parent.mkdir(parents=True, exist_ok=True)
    if not keep:
        for suffix in ("", "-wal", "-shm"):
            Path(f"{path}{suffix}").unlink(missing_ok=True)


def _serve(app: Any, host: str, port: int) -> tuple[Any, threading.Thread]:
    import uvicorn

    server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning", loop="asyncio"))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the tool server did not start")
        time.sleep(0.05)
    return server, thread


def _bound_port(server: Any) -> int:
    for srv in getattr(server, "servers", []):
        for sock in srv.sockets:
            return int(sock.getsockname()[1])
    return int(server.config.port)


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def _show_version(store: Any, seen: int) -> int:
    """Print the newest version's line when it is not ``seen``; the newest version."""
    v = store.latest_version() or 0
    if v != seen:
        snap = store.latest()
        print(
            f"  v{v}: {len(snap.active_objects)} objects, {snap.mapper.frames} frames, {snap.gaussian_count} Gaussians"
        )
    return v


def _pose(p: Any) -> str:
    return "unknown" if p is None else f"({p.x:.2f}, {p.y:.2f}) yaw {p.yaw:.2f} rad"


def run(args: argparse.Namespace) -> int:
    from mapper import IngestBeacon
    from mapper.semantics import LiveConfig, start_live_mapping
    from router import Agent, Router, RouterConfig, RouterInput
    from scene_model import open_store

    from ._app import create_app
    from ._exposure import DEV_TOKENS, ExposureError, check_exposure, env_tokens
    from ._settings import ServerSettings
    from .client_static import client_url
    from .streaming import StereoSettings

    try:  # before mapping anything: the demo never exposes the public dev tokens
        tokens = env_tokens()
        check_exposure(args.host, dict(DEV_TOKENS) if tokens is None else tokens)
    except (ExposureError, ValueError, OSError) as exc:
        print(f"cogreal demo: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, _interrupt)  # stop like Ctrl-C: mapper, server and store closed, exit 0
    t_start = time.monotonic()
    _fresh_sqlite(args.db, args.keep)
    cfg = LiveConfig(pace=None if args.fast else 1.0, max_frames=args.frames)
    source: Any = None
    if getattr(args, "ros2", False):
        from mapper._errors import MapperError
        from mapper.ros2 import Ros2Source
        from mapper.ros2 import _cli as ros2_cli

        try:
            icfg = ros2_cli.ingest_config(args)
            cfg = ros2_cli.live_config(args, icfg).model_copy(update={"max_frames": args.frames})
            source = Ros2Source(icfg)
            source.start()
        except MapperError as exc:
            print(f"cogreal demo: {exc}", file=sys.stderr)
            return 2
    # open (and so create) the store before the mapper thread does: two first opens of a new SQLite
    # file race on creating its schema
    store = open_store(args.db)
    # lit while the mapper works on a frame: the remote-stereo eyes render between frames
    beacon = IngestBeacon.create()
    handle = start_live_mapping(source if source is not None else args.data, args.db, cfg, beacon=beacon)
    served: list[tuple[Any, threading.Thread]] = []
    code = 0
    try:
        what = "the bundled living room" if args.data is None else args.data
        if source is not None:
            what = f"ROS 2 {source.config.color_topic} + {source.config.depth_topic}"
        print(f"cogreal demo: mapping {what} -> {args.db}")

        while store.latest_version() is None:
            if handle.error is not None:
                raise handle.error
            if not handle.thread.is_alive():
                raise RuntimeError("the mapper stopped before publishing a version")
            time.sleep(0.1)
        t_first = time.monotonic()
        print(f"  first Scene Model version published after {t_first - t_start:.1f} s")

        settings = ServerSettings.from_env(db_url=args.db, host=args.host, port=args.port)
        app = create_app(settings, store=store)
        app.state.stereo_settings = StereoSettings(ingest_beacon=str(beacon.path))
        server, thread = _serve(app, args.host, args.port)
        served.append((server, thread))
        port = _bound_port(server)
        print(f"  tool server: http://{args.host}:{port}  (docs /docs, MCP /mcp, PTT /v1/ptt)")
        print("  local-dev tokens: dev-viewer, dev-agent, dev-operator (Authorization: Bearer ...)")
        print(f"  operator client: {client_url(args.host, port)}  (open it in a browser, token dev-operator)")

        ctx, gate = app.state.ctx, app.state.gate
        # the server's start loaded the speech model and the text embeddings in the background
        seen = 0
        while (
            handle.thread.is_alive()
            # half the run watches the map grow, counted from the first version (a slow start does not
            # eat it: on a loaded machine the first version can take longer than that half)
            and (args.duration is None or time.monotonic() - t_first < args.duration / 2)
            and (source is None or time.monotonic() - t_first < args.ros2_warmup)  # a live map never ends
        ):
            seen = _show_version(store, seen)
            time.sleep(0.2)
        seen = _show_version(store, seen)  # the mapper's last publish (it may land as its thread ends)
        if handle.error is not None:
            raise handle.error
        agent = Agent(Router(RouterConfig(), tools=ctx), ctx, gate=gate)
        for utterance in args.say or DEFAULT_SCRIPT:
            result = agent.handle(RouterInput(utterance=utterance, session_id="demo", role="operator"))
            d = result.decision
            name = getattr(d, "name", None)
            kind = d.kind + (f" {name}" if name else "")
            ms = result.latency_ms.get("total", 0.0)
            print(
                f"  you> {utterance}\n  cr > [{kind}, v{store.latest_version()}, {ms:.1f} ms] {result.reply}"
            )

        # the operator's "yes" released a goal: follow the simulated robot (0.40 m/s) to its arrival
        deadline = time.monotonic() + 60
        reported: dict[str, str] = {}
        while time.monotonic() < deadline and any(
            m.status in ("accepted", "running") for m in ctx.robot.missions()
        ):
            for m in ctx.robot.missions():
                if reported.get(m.mission_id) != m.status:
                    reported[m.mission_id] = m.status
                    print(
                        f"  robot: mission {m.mission_id} {m.mission} -> {m.status}, pose {_pose(ctx.robot.pose())}"
                    )
            time.sleep(0.5)
        for m in ctx.robot.missions():
            if reported.get(m.mission_id) != m.status:
                print(
                    f"  robot: mission {m.mission_id} {m.mission} -> {m.status}, pose {_pose(ctx.robot.pose())}"
                )

        told = False
        while args.duration is None or time.monotonic() - t_start < args.duration:
            if handle.error is not None:
                raise handle.error
            time.sleep(0.5)
            if not told and not handle.thread.is_alive():
                told = True
                print(f"  mapping finished at version {store.latest_version()}; still serving")
        print(
            f"cogreal demo: done; latest version {store.latest_version()}; robot pose {_pose(ctx.robot.pose())}"
        )
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (turned into the same)
        print(f"cogreal demo: stopped; latest version {store.latest_version()}")
    except Exception as exc:
        from mapper._errors import StreamError

        if not isinstance(exc, StreamError):
            raise
        print(f"cogreal demo: {exc}", file=sys.stderr)  # the robot's stream failed: a clean exit 2
        code = 2
    finally:
        handle.stop()
        if source is not None:
            source.close()
        for server, thread in served:
            server.should_exit = True
            thread.join(timeout=3)
        handle.thread.join(timeout=3)  # a frame in flight may not finish: its version is not published
        store.close()
        beacon.close()
    # a model still loading in a background thread (C++: it cannot be interrupted) must not keep the
    # process alive or abort its exit; the store is closed and SQLite's WAL keeps it consistent
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
