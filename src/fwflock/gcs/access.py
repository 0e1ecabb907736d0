"""Who may use the ground control station: a token, Host and Origin allowlists, security headers.

The station follows what Jupyter Server does for a local server that can act on the user's behalf:

- **A token.** A random one per run (:func:`new_token`), printed in the URL that ``fwflock gcs``
  shows. ``GET /?token=...`` sets it in a cookie (``HttpOnly``, ``SameSite=Strict``, one name per
  port) and redirects to the page; every later request carries the cookie. Scripts may send
  ``?token=`` or ``Authorization: token ...`` instead. Every route needs it except a landing page
  at ``/`` that says where to find the URL. Comparison is constant-time (:func:`hmac.compare_digest`).
- **Host.** A request whose ``Host`` header names none of the server's own names gets 421, so a
  page served from a rebinding DNS name cannot read or fly anything.
- **Origin.** A WebSocket handshake whose ``Origin`` is not one of the server's own origins (or one
  added with ``--allow-origin``) is refused before it is accepted, with a logged line naming it.
  No Origin, and ``null``, are refused too: every browser sends one.
- **Headers.** ``Content-Security-Policy`` (``default-src 'self'``, ``frame-ancestors 'none'``),
  ``X-Frame-Options: DENY``, ``X-Content-Type-Options: nosniff``, ``Referrer-Policy: no-referrer``
  and ``Cache-Control: no-store`` on every HTTP response.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from http.cookies import SimpleCookie
from urllib.parse import parse_qs, urlsplit

from starlette.datastructures import Headers
from starlette.responses import HTMLResponse, PlainTextResponse, RedirectResponse

log = logging.getLogger("fwflock.gcs")

LOCAL_NAMES = ("127.0.0.1", "localhost", "[::1]")
"""The loopback names every station answers to."""

SECURITY_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' data:; object-src 'none'; base-uri 'none'; "
        "form-action 'none'; frame-ancestors 'none'"
    ),
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}

LANDING = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>fwflock ground control station</title></head>
<body><h1>fwflock ground control station</h1>
<p>This station needs its token: open the URL printed in the terminal by <code>fwflock gcs</code>
(<code>http://HOST:PORT/?token=...</code>).</p></body></html>
"""


def new_token() -> str:
    """A random token: 32 bytes from :mod:`secrets`, URL-safe (43 characters)."""
    return secrets.token_urlsafe(32)


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and the IPv4/IPv6 loopback addresses (``127.0.0.0/8``, ``::1``)."""
    name = host.strip("[]").lower()
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def _name(host: str) -> str:
    """A host as it appears in a ``Host`` header or a URL: lower case, IPv6 in brackets."""
    host = host.strip().lower()
    if ":" in host and not host.startswith("["):
        return f"[{host}]"
    return host


def host_name(header: str) -> str:
    """The name part of a ``Host`` header value (``127.0.0.1:8765`` -> ``127.0.0.1``)."""
    header = header.strip().lower()
    if header.startswith("["):
        return header[: header.find("]") + 1] if "]" in header else header
    return header.rsplit(":", 1)[0] if header.count(":") == 1 else header


@dataclass(frozen=True)
class Access:
    """What a request must carry: the token (None: none needed), a Host name and, for the
    WebSocket, an Origin from these sets."""

    token: str | None
    hosts: frozenset[str]
    origins: frozenset[str]
    port: int
    secure: bool = False

    @classmethod
    def for_server(
        cls,
        host: str,
        port: int,
        token: str | None,
        secure: bool = False,
        allow_hosts: Iterable[str] = (),
        allow_origins: Iterable[str] = (),
    ) -> Access:
        """The allowlists of a server bound to ``host:port``: the loopback names, ``host`` itself
        (unless it is a wildcard such as 0.0.0.0), ``allow_hosts``, and their origins with this
        scheme and port, plus ``allow_origins`` as given."""
        names = set(LOCAL_NAMES) | {_name(h) for h in allow_hosts}
        if host not in ("0.0.0.0", "::", ""):
            names.add(_name(host))
        scheme = "https" if secure else "http"
        origins = {f"{scheme}://{n}:{port}" for n in names} | {o.rstrip("/").lower() for o in allow_origins}
        names |= {_name(urlsplit(o).hostname or "") for o in allow_origins}
        return cls(token, frozenset(names - {""}), frozenset(origins), port, secure)

    @property
    def cookie(self) -> str:
        """The cookie's name: one per port, since cookies do not tell ports apart."""
        return f"fwflock_gcs_token_{self.port}"

    def host_ok(self, header: str | None) -> bool:
        return header is not None and host_name(header) in self.hosts

    def token_ok(self, given: str | None) -> bool:
        if self.token is None:
            return True
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    def given_token(self, headers: Headers, query: str) -> tuple[str | None, str | None]:
        """``(from the cookie or the Authorization header, from the query string)``."""
        held = None
        if "cookie" in headers:
            jar = SimpleCookie()
            try:
                jar.load(headers["cookie"])
            except Exception:  # a malformed cookie header is no token
                jar = SimpleCookie()
            if self.cookie in jar:
                held = jar[self.cookie].value
        scheme, _, value = headers.get("authorization", "").partition(" ")
        if held is None and scheme.lower() in ("token", "bearer") and value.strip():
            held = value.strip()
        asked = parse_qs(query).get("token", [None])[-1]
        return held, asked


class AccessMiddleware:
    """ASGI middleware that enforces an :class:`Access` on every HTTP request and WebSocket handshake."""

    def __init__(self, app, access: Access) -> None:
        self.app, self.access = app, access

    async def __call__(self, scope, receive, send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        a = self.access
        headers = Headers(scope=scope)
        client = (scope.get("client") or ("?",))[0]
        path = scope.get("path", "")
        if not a.host_ok(headers.get("host")):
            log.warning("refused %s %s from %s: Host %r is not one of this station's names", kind, path, client,
                        headers.get("host"))  # fmt: skip
            await self._deny(
                scope, receive, send, 421, "misdirected request: this station does not answer to that Host"
            )
            return
        if kind == "websocket":
            origin = headers.get("origin")
            if origin is None or origin.rstrip("/").lower() not in a.origins:
                log.warning("refused a WebSocket from %s: Origin %r is not this station's (allowed: %s)", client,
                            origin, ", ".join(sorted(a.origins)))  # fmt: skip
                await self._deny(scope, receive, send, 403, "origin not allowed")
                return
        held, asked = a.given_token(headers, scope.get("query_string", b"").decode("latin-1"))
        if kind == "http" and path == "/" and asked is not None and a.token_ok(asked):
            # The printed URL: keep the token in a cookie and show the page without it in the address bar.
            response = RedirectResponse("/", status_code=303, headers=SECURITY_HEADERS)
            response.set_cookie(a.cookie, asked, httponly=True, samesite="strict", secure=a.secure, path="/")
            await response(scope, receive, send)
            return
        given = asked if asked is not None else held
        if not a.token_ok(given):
            if given is not None:
                log.warning("refused %s %s from %s: wrong token", kind, path, client)
            if kind == "http" and path == "/" and given is None:
                await HTMLResponse(LANDING, status_code=401, headers=SECURITY_HEADERS)(scope, receive, send)
            else:
                code = 401 if given is None else 403
                await self._deny(scope, receive, send, code, "this station needs its token: open the printed URL")
            return
        if kind == "websocket":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message) -> None:
            if message["type"] == "http.response.start":
                extra = [(k.lower().encode(), v.encode()) for k, v in SECURITY_HEADERS.items()]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        await self.app(scope, receive, send_with_headers)

    @staticmethod
    async def _deny(scope, receive, send, status: int, text: str) -> None:
        if scope["type"] == "websocket":  # closing before accept: the server answers the handshake with 403
            await send({"type": "websocket.close", "code": 1008, "reason": text[:120]})
            return
        await PlainTextResponse(text, status_code=status, headers=SECURITY_HEADERS)(scope, receive, send)


__all__ = ["LOCAL_NAMES", "SECURITY_HEADERS", "Access", "AccessMiddleware", "is_loopback", "new_token"]
