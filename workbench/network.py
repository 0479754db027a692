"""Checks and addresses for the workbench's local servers (Viser app, Rerun web viewer)."""

from __future__ import annotations

import socket

from ramvsnet.errors import InputError

__all__ = ["check_port_free", "url_host"]


def url_host(host: str) -> str:
    """``host`` as it goes into a URL (IPv6 literals in brackets)."""
    return f"[{host}]" if ":" in host else host


def check_port_free(host: str, port: int, option: str = "--port") -> None:
    """Raise InputError unless ``host:port`` can be bound now (port 0: only check that ``host`` is local).

    Servers that silently move to the next free port, or fail deep inside a library, are checked with this first
    so the user gets one line naming the option.
    """
    if not 0 <= port < 65536:
        raise InputError(option, "", f"{port} is not a port number (0–65535)")
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.bind((host, port))
    except socket.gaierror:
        raise InputError("--host", "", f"{host!r} is not an address of this machine") from None
    except OSError as error:
        if port == 0:  # any port would do: the address itself is unusable
            raise InputError("--host", "", f"cannot listen on {host!r} ({error.strerror or error})") from None
        raise InputError(option, "", f"{host}:{port} is not available ({error.strerror or error}); pick another "
                                     f"with {option}") from None
