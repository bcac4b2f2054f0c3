"""Who a ``cogreal mcp`` (stdio) process is: the role it serves its one client with.

stdio has no bearer token: whoever can start the process (a desktop MCP host, from its config file)
talks to it. ``viewer`` and ``agent`` can only read and *propose* robot motion, so they need nothing
more than the flag. ``operator`` releases robot motion (an elicitation answered *accept* goes through
the confirmation gate with the operator role), so it is refused unless both hold:

- the flag: ``--role operator`` (never the default), and
- a secret: ``COGREAL_MCP_TOKEN`` in the process's environment is a token that the deployment's token
  table (``COGREAL_TOKENS`` / ``COGREAL_TOKENS_FILE``, the same table ``cogreal serve`` uses) maps to
  ``operator``. The public local-dev tokens (``dev-operator``, ...) are not accepted here: they are
  documented, so they would prove nothing.

A token given with a lower ``--role`` caps it: ``--role agent`` with a viewer's token is refused (a
token never grants more than its role). Standard library only (runs before anything heavy loads)."""

from __future__ import annotations

import os
from collections.abc import Mapping

from ._exposure import DEV_TOKENS, Role, env_tokens, principal_id

TOKEN_ENV = "COGREAL_MCP_TOKEN"
_RANK = {Role.VIEWER: 0, Role.AGENT: 1, Role.OPERATOR: 2}


class StdioRoleError(ValueError):
    """The stdio process may not serve the role it was asked for (``cogreal mcp`` exits 2)."""

    def __init__(self, reason: str, *, field: str) -> None:
        self.reason = reason
        self.field = field
        super().__init__(f"{field}: {reason}")


def stdio_role(requested: Role, environ: Mapping[str, str] | None = None) -> tuple[Role, str]:
    """(role, principal) for a stdio server started with ``--role requested``; ``StdioRoleError`` if refused.

    The principal is ``tok-<hash>`` of the token when one is given (as over HTTP), else ``stdio``."""
    env = os.environ if environ is None else environ
    token = env.get(TOKEN_ENV, "").strip()
    if not token:
        if requested is Role.OPERATOR:
            raise StdioRoleError(
                f"--role operator needs {TOKEN_ENV} set to an operator token of COGREAL_TOKENS / "
                "COGREAL_TOKENS_FILE (stdio has no bearer token; operator releases robot motion)",
                field=TOKEN_ENV,
            )
        return requested, "stdio"
    if token in DEV_TOKENS:
        raise StdioRoleError(
            f"{TOKEN_ENV} is a public local-dev token; configure a secret one in COGREAL_TOKENS",
            field=TOKEN_ENV,
        )
    try:
        table = env_tokens(env)
    except (ValueError, OSError) as exc:
        raise StdioRoleError(str(exc), field="COGREAL_TOKENS") from exc
    role = (table or {}).get(token)
    if role is None:
        raise StdioRoleError(
            f"{TOKEN_ENV} is not a token of COGREAL_TOKENS / COGREAL_TOKENS_FILE", field=TOKEN_ENV
        )
    if _RANK[requested] > _RANK[role]:
        raise StdioRoleError(
            f"--role {requested.value} is above the token's role '{role.value}'", field="role"
        )
    return requested, principal_id(token)
