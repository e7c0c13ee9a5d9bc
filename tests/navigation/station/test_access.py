"""Who may reach the station: bind, token and origin checks (navigation.station.access)."""

from __future__ import annotations

import pytest

from navigation.station.access import check_bind, is_loopback, same_origin, token_ok
from navigation.station.server import check_bind as server_check_bind
from planning.errors import InputError

TOKEN = "0123456789abcdef-token"


def test_bind_checks():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    check_bind("127.0.0.1", None)
    check_bind("0.0.0.0", TOKEN)
    with pytest.raises(InputError, match="--host"):
        check_bind("0.0.0.0", None)
    with pytest.raises(InputError, match="--token"):
        check_bind("127.0.0.1", "short")
    assert server_check_bind is check_bind  # still importable where the CLI takes it


def test_token_and_origin():
    assert token_ok(None, "") and token_ok(None, "anything")
    assert token_ok(TOKEN, TOKEN) and not token_ok(TOKEN, "") and not token_ok(TOKEN, "wrong")
    assert same_origin(None, "127.0.0.1:8765")
    assert same_origin("http://127.0.0.1:8765", "127.0.0.1:8765")
    assert not same_origin("http://evil.example", "127.0.0.1:8765")
