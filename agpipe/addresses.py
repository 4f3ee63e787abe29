"""Dask scheduler addresses, checked before anything connects to them.

Dask takes ``PROTOCOL://HOST:PORT`` (``tcp``, ``tls``, ``ws``, ``wss``, ``ucx``) or ``HOST:PORT``
(``tcp``), and ``inproc://...`` inside one process. A typo (``notaurl``, ``tcp://host``,
``tcp://host:99999``) would otherwise surface as a ValueError or a connection timeout after
tens of seconds; here it is one :class:`~agpipe.errors.ConfigError` at once.
"""

from __future__ import annotations

import re

from agpipe.errors import ConfigError

__all__ = ["PROTOCOLS", "check_scheduler_address"]

PROTOCOLS = ("tcp", "tls", "ws", "wss", "ucx")
_HOST = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)$")


def check_scheduler_address(address: str) -> str:
    """``address`` stripped, if it is a Dask scheduler address (see the module docstring);
    ConfigError otherwise (the caller names the option or key)."""
    text = address.strip()
    expected = f"expected {'|'.join(PROTOCOLS)}://HOST:PORT or HOST:PORT"
    protocol, sep, rest = text.partition("://")
    if not sep:
        protocol, rest = "tcp", text
    elif protocol == "inproc" and rest:
        return text
    if protocol not in PROTOCOLS:
        raise ConfigError(f"{address!r}: unknown protocol {protocol!r}; {expected}")
    host, colon, port = rest.rpartition(":")
    if not colon or not host or not _HOST.match(host) or not port.isdigit():
        raise ConfigError(f"{address!r} is not a Dask scheduler address; {expected}")
    if not 1 <= int(port) <= 65535:
        raise ConfigError(f"{address!r}: port {port} is not in the range 1 to 65535")
    return text
