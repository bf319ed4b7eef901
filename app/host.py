"""Checking the address ``gmti-bias serve`` is to listen on, before a server starts."""
from __future__ import annotations

import socket
import threading

from .text import one_line


class HostError(ValueError):
    """The address to serve on cannot be resolved or bound (str: ``HOST: cannot bind (why)``)."""


def check_host(host: str, timeout_s: float = 10.0) -> None:
    """Raise HostError at once if no server could listen on ``host``.

    viser tries port after port on *any* OSError and, when none works, waits forever without a
    word: an address that does not resolve (999.1.1.1) or is not this machine's (192.0.2.1)
    would hang ``serve``. So resolve it as asyncio will (every address it gives) and bind a
    socket to each on an ephemeral port: a busy *port* stays viser's business (it takes the
    next free one), a bad *address* fails here. The name look-up gets ``timeout_s`` seconds.
    """
    found: dict = {}

    def resolve():
        try:
            found["infos"] = socket.getaddrinfo(host or None, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        except (OSError, UnicodeError) as exc:
            found["error"] = exc

    looker = threading.Thread(target=resolve, name="resolve-host", daemon=True)
    looker.start()
    looker.join(timeout_s)
    if looker.is_alive():
        raise HostError(f"{host}: cannot bind (no answer from the name look-up in {timeout_s:g} s)")
    if "error" in found:
        raise HostError(f"{host}: cannot bind ({_os_reason(found['error'])})")
    for family, type_, proto, _, addr in dict.fromkeys(found["infos"]):
        try:
            with socket.socket(family, type_, proto) as sock:
                if family == socket.AF_INET6 and hasattr(socket, "IPPROTO_IPV6"):
                    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)  # as asyncio binds
                sock.bind((addr[0], 0) + tuple(addr[2:]))
        except OSError as exc:
            raise HostError(f"{host}: cannot bind ({_os_reason(exc)})") from None


def _os_reason(exc: BaseException) -> str:
    return one_line(getattr(exc, "strerror", None) or exc or type(exc).__name__, 200)
