"""What parameter files and environment variables share: the error that names the file (or
variable) and the key, the short repr of a user's value in a message, and the form of a Dask
scheduler address. The lowest module of the library (imports nothing of it), so that
:mod:`rfstudy.core.params`, :mod:`rfstudy.core.envvars` and :mod:`rfstudy.core.budget` use them without a circle.
"""
from __future__ import annotations

import re
import reprlib
from typing import Any

_short_repr = reprlib.Repr()
_short_repr.maxlevel, _short_repr.maxlist, _short_repr.maxdict = 2, 4, 4
_short_repr.maxstring, _short_repr.maxother, _short_repr.maxlong = 40, 40, 40


def short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to a short prefix (never expands a large or nested value)."""
    text = _short_repr.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class ParamsError(ValueError):
    """A bad parameter file or override; the message names the file and the key."""

    def __init__(self, source: str, key: str | None, message: str):
        self.source, self.key = str(source), key
        if key is not None and len(str(key)) > 80:     # keys come from the user too
            key = str(key)[:77] + "..."
        where = f"{self.source}: " + (f"key '{key}': " if key else "")
        super().__init__(where + message)


# Dask scheduler addresses (run.scheduler, --scheduler, RFSTUDY_SCHEDULER). STUDY DECISION: an
# address, not a scheduler file: [scheme://]host:port with a scheme Dask connects over (tcp by
# default), a host name, an IPv4 address or a bracketed IPv6 address, and a port in 1..65535.
SCHEDULER_SCHEMES = ("tcp", "tls", "ucx", "ws", "wss")
_HOST = r"(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*)"
SCHEDULER_ADDRESS = re.compile(rf"(?:(?P<scheme>[a-z]+)://)?(?P<host>{_HOST}):(?P<port>[0-9]{{1,5}})")


def scheduler_problem(address: Any) -> str | None:
    """Why ``address`` is not a Dask scheduler address, or None when it is one (or is empty)."""
    if not isinstance(address, str):
        return f"must be a scheduler address, got {short(address)}"
    if not address:
        return None
    m = SCHEDULER_ADDRESS.fullmatch(address)
    forms = f"({'|'.join(SCHEDULER_SCHEMES)})://host:port or host:port, e.g. tcp://127.0.0.1:8786 (or empty)"
    if m is None:
        return f"must be a scheduler address {forms}, got {short(address)}"
    if m["scheme"] is not None and m["scheme"] not in SCHEDULER_SCHEMES:
        return f"unknown scheme {m['scheme']!r}: must be one of {', '.join(SCHEDULER_SCHEMES)}"
    if not 1 <= int(m["port"]) <= 65535:
        return f"port {m['port']} must be in 1..65535, got {short(address)}"
    return None
