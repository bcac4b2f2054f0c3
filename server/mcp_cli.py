"""``cogreal mcp``: the tool registry as an MCP server on stdio (for desktop MCP clients)."""

from __future__ import annotations

import argparse

from ._settings import Role, ServerSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db", default=None, help="store URL (sqlite:///FILE.db or postgresql+psycopg://...)"
    )
    parser.add_argument(
        "--role",
        choices=[r.value for r in Role],
        default=Role.AGENT.value,
        help="what the stdio client may call and confirm; operator (robot motion confirmed over elicitation) "
        "also needs COGREAL_MCP_TOKEN set to an operator token of COGREAL_TOKENS / COGREAL_TOKENS_FILE",
    )
    parser.add_argument(
        "--no-embeddings", action="store_true", help="find_objects without the MiniLM embeddings"
    )


def run(args: argparse.Namespace) -> int:
    import sys

    from ._stdio_role import StdioRoleError, stdio_role

    try:  # before anything opens: a refused role starts nothing
        role, principal = stdio_role(Role(args.role))
    except StdioRoleError as exc:
        print(f"cogreal mcp: refused: {exc.reason} (field {exc.field})", file=sys.stderr)
        return 2
    import anyio

    from scene_model import open_store
    from tools import ToolContext, WallClock

    from ._mcp import RegistryMCPServer, fixed_role

    settings = ServerSettings.from_env(**({"db_url": args.db} if args.db else {}))
    cfg = settings.tools
    if args.no_embeddings:
        cfg = cfg.model_copy(update={"search": cfg.search.model_copy(update={"embeddings": False})})
    store = open_store(settings.db_url)
    ctx = ToolContext(store, cfg, clock=WallClock())
    server = RegistryMCPServer(ctx, fixed_role(role))
    print(f"cogreal mcp: stdio, role {role.value} (principal {principal})", file=sys.stderr)

    async def main() -> None:
        async with anyio.create_task_group() as tg:

            async def tick() -> None:
                while True:
                    await anyio.to_thread.run_sync(ctx.advance)
                    await anyio.sleep(settings.tick_s)

            tg.start_soon(tick)
            tg.start_soon(server.hub.run, settings.version_feed_s)  # resources/updated, list_changed
            await server.run_stdio_async()
            tg.cancel_scope.cancel()

    try:
        anyio.run(main)
    finally:
        store.close()
    return 0
