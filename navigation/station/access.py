"""Who may reach the navigation station: the bind check, the token and the origin check.

The station's server (:mod:`navigation.station.server`) asks this module three things:

* :func:`check_bind` before it listens: a non-loopback address needs a token of at least
  :data:`MIN_TOKEN` characters;
* :func:`token_ok` on ``/`` and ``/ws``: the ``?token=...`` given, compared in constant time;
* :func:`same_origin` on ``/ws``: a WebSocket opened by a page of another origin is refused
  (a browser always sends ``Origin``; a client without one is not a page).
"""

from __future__ import annotations

import hmac
import ipaddress
from urllib.parse import urlsplit

from planning.errors import InputError

#: The shortest token accepted [characters].
MIN_TOKEN = 16


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (``localhost``, 127.0.0.0/8, ``::1``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(host: str, token: str | None) -> None:
    """Refuse to serve on a non-loopback ``host`` without a ``token`` of at least
    :data:`MIN_TOKEN` characters (:class:`~planning.errors.InputError`)."""
    if token is not None and len(token) < MIN_TOKEN:
        raise InputError(field="--token", value="(hidden)", expected=f"≥ {MIN_TOKEN} characters")
    if not is_loopback(host) and token is None:
        raise InputError(
            field="--host", value=host, expected="a loopback address, or --token with any other"
        )


def token_ok(token: str | None, given: str) -> bool:
    """Whether a request's ``given`` token opens a station with ``token`` (any request when
    ``token`` is ``None``); compared in constant time."""
    if token is None:
        return True
    return hmac.compare_digest(given.encode(), token.encode())


def same_origin(origin: str | None, host: str) -> bool:
    """Whether a WebSocket's ``Origin`` header (``None``: not sent) is the page's own
    ``host`` (``host:port`` of the request)."""
    return origin is None or urlsplit(origin).netloc == host


__all__ = ["MIN_TOKEN", "check_bind", "is_loopback", "same_origin", "token_ok"]
