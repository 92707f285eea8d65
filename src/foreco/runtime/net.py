"""UDP helpers: endpoints as ``host:port`` strings, sockets bound with a large receive buffer."""

from __future__ import annotations

import socket

from foreco.errors import ConfigError

__all__ = ["bind_udp", "format_endpoint", "free_tcp_port", "parse_endpoint"]

#: Receive buffer asked for (the kernel caps it at ``net.core.rmem_max``).
DEFAULT_RCVBUF = 4 * 1024 * 1024


def parse_endpoint(text: str | tuple, name: str = "address") -> tuple[str, int]:
    """``"127.0.0.1:9000"`` (or a ``(host, port)`` pair) -> ``("127.0.0.1", 9000)``."""
    if isinstance(text, tuple) and len(text) == 2:
        host, port = text
    else:
        host, sep, port = str(text).rpartition(":")
        if not sep or not host:
            raise ConfigError(f"'{name}' must be HOST:PORT, got {text!r}")
    try:
        port = int(port)
    except (TypeError, ValueError):
        raise ConfigError(f"'{name}' port must be an integer, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"'{name}' port must be in 0..65535, got {port}")
    return str(host), port


def format_endpoint(address: tuple[str, int]) -> str:
    """``("127.0.0.1", 9000)`` -> ``"127.0.0.1:9000"``."""
    return f"{address[0]}:{address[1]}"


def bind_udp(address: str | tuple = "127.0.0.1:0", rcvbuf: int = DEFAULT_RCVBUF,
             name: str = "listen") -> socket.socket:
    """A UDP socket bound to ``address`` (port 0: a free port; read ``getsockname()``)."""
    host, port = parse_endpoint(address, name)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(rcvbuf))
    except OSError:
        pass
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise ConfigError(f"cannot bind '{name}' to {host}:{port}: {exc.strerror or exc}") from None
    return sock


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (for a Zenoh endpoint or a ROS master on loopback)."""
    with socket.socket() as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def udp_sender() -> socket.socket:
    """An unbound UDP socket for sending."""
    return socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
