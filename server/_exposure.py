"""Roles, the local-dev tokens and the loopback rule: standard library only, so ``cogreal serve`` can
refuse an exposed configuration before it imports anything heavy."""

from __future__ import annotations

import hashlib
import ipaddress
import os
from collections.abc import Mapping
from enum import StrEnum
from pathlib import Path


class Role(StrEnum):
    VIEWER = "viewer"  # read tools, the scene, events
    AGENT = "agent"  # + session tools + robot tools (which only propose)
    OPERATOR = "operator"  # everything, and the only role that accepts or declines a proposal


# Local-development tokens (documented in docs/tools.md). Override them for any shared deployment.
DEV_TOKENS: dict[str, Role] = {
    "dev-viewer": Role.VIEWER,
    "dev-agent": Role.AGENT,
    "dev-operator": Role.OPERATOR,
}


def principal_id(token: str) -> str:
    """A token's stable id (a hash, never the token itself): sessions and audit records name it."""
    return "tok-" + hashlib.sha256(token.encode("utf-8", "surrogatepass")).hexdigest()[:16]


def is_loopback(host: str) -> bool:
    """True for a bind address only this machine can reach (127.0.0.0/8, ::1, localhost)."""
    h = host.strip().strip("[]").lower()
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


class ExposureError(ValueError):
    """Settings that would expose the local-dev tokens on a non-loopback address."""


def check_exposure(host: str, tokens: dict[str, Role]) -> None:
    """``ExposureError`` when ``host`` is not loopback and a local-dev token (``DEV_TOKENS``) is configured:
    the dev tokens are public (documented, in /openapi.json) and are never accepted off loopback."""
    if is_loopback(host):
        return
    dev = sorted(t for t in tokens if t in DEV_TOKENS)
    if dev or not tokens:
        raise ExposureError(
            f"refusing to serve on non-loopback host {host!r} with the public local-dev tokens "
            f"({', '.join(dev) or 'no tokens'}): set COGREAL_TOKENS='token:role,...' (or COGREAL_TOKENS_FILE) "
            "with your own secret tokens, or bind 127.0.0.1"
        )


def parse_tokens(text: str) -> dict[str, Role]:
    """``token:role,token:role`` (or one pair a line) -> tokens; ``ValueError`` naming a bad pair."""
    out: dict[str, Role] = {}
    for pair in text.replace("\n", ",").split(","):
        if not pair.strip():
            continue
        token, sep, role = pair.partition(":")
        if not sep or not token.strip():
            raise ValueError(f"COGREAL_TOKENS: {pair.strip()!r} is not 'token:role'")
        try:
            out[token.strip()] = Role(role.strip())
        except ValueError:
            raise ValueError(
                f"COGREAL_TOKENS: role {role.strip()!r} is not one of viewer, agent, operator"
            ) from None
    return out


def env_tokens(environ: Mapping[str, str] | None = None) -> dict[str, Role] | None:
    """The tokens ``COGREAL_TOKENS`` and ``COGREAL_TOKENS_FILE`` configure (None: neither is set)."""
    env = os.environ if environ is None else environ
    toks = env.get("COGREAL_TOKENS", "")
    if path := env.get("COGREAL_TOKENS_FILE"):
        lines = Path(path).read_text(encoding="utf-8").splitlines()
        toks = ",".join([toks, *(ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#"))])
    return parse_tokens(toks) if toks.strip(", \n") else None
