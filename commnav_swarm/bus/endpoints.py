"""Zenoh endpoints given on the command line (``--listen``, ``--connect``), checked before any process starts.

An endpoint is ``<protocol>/<address>`` (Zenoh's locator syntax); for the IP protocols the address is
``host:port`` (IPv6 hosts in brackets). Checking it here turns a mistake into one line naming the option, instead
of a Zenoh error from deep inside a session after the children were spawned.
"""

from __future__ import annotations

import errno
import socket
import time
from dataclasses import dataclass

from commnav_swarm.errors import UsageError

IP_PROTOCOLS = ("tcp", "tls", "udp", "quic", "ws")
"""Protocols whose address is host:port."""
OTHER_PROTOCOLS = ("unixsock-stream", "unixpipe", "serial", "vsock")
REACH_TIMEOUT_S = 5.0
"""How long ``commnav up --connect`` tries to reach the router before it gives up."""
TLS_PROTOCOLS = ("tls", "quic")
"""The Zenoh link protocols the router's ``transport.link.tls`` settings secure: a secure router listens on these
only (a ``tcp/`` listener would let anyone in without a certificate)."""


@dataclass(frozen=True, slots=True)
class Endpoint:
    protocol: str
    host: str  # "" for non-IP protocols
    port: int | None


def parse_endpoint(spec: str, option: str) -> Endpoint:
    """Split and check ``spec``; raise UsageError naming ``option`` and the problem."""
    example = f"e.g. {option} tcp/127.0.0.1:7447"
    protocol, slash, address = spec.partition("/")
    address = address.split("#", 1)[0]  # Zenoh's per-endpoint configuration suffix
    if not slash or not address:
        raise UsageError(f"{option} {spec!r}: expected <protocol>/<address>, {example}")
    if protocol in OTHER_PROTOCOLS:
        return Endpoint(protocol, "", None)
    if protocol not in IP_PROTOCOLS:
        known = ", ".join((*IP_PROTOCOLS, *OTHER_PROTOCOLS))
        raise UsageError(f"{option} {spec!r}: unknown protocol {protocol!r} (one of {known})")
    host, colon, port_text = address.rpartition(":")
    host = host.strip("[]")
    if not colon or not host:
        raise UsageError(f"{option} {spec!r}: expected {protocol}/<host>:<port>, {example}")
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise UsageError(f"{option} {spec!r}: the port must be a number 0..65535, not {port_text!r}")
    return Endpoint(protocol, host, int(port_text))


def check_listen(spec: str, option: str = "--listen") -> Endpoint:
    """A syntactically valid endpoint whose TCP port (if any) this machine can bind now."""
    ep = parse_endpoint(spec, option)
    if ep.protocol not in ("tcp", "tls", "ws") or not ep.port:
        return ep
    try:
        infos = socket.getaddrinfo(ep.host, ep.port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise UsageError(f"{option} {spec}: unknown host {ep.host!r} ({exc.strerror})") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise UsageError(f"{option} {spec}: port {ep.port} is already in use on {ep.host}") from None
            if exc.errno == errno.EADDRNOTAVAIL:
                raise UsageError(f"{option} {spec}: {ep.host} is not an address of this machine") from None
            raise UsageError(f"{option} {spec}: cannot listen there ({exc.strerror})") from None
    return ep


def check_secure_listen(spec: str) -> None:
    """A UsageError naming ``--listen`` unless ``spec`` is an endpoint of one of :data:`TLS_PROTOCOLS`."""
    if spec.partition("/")[0] not in TLS_PROTOCOLS:
        forms = " or ".join(f"{p}/HOST:PORT" for p in TLS_PROTOCOLS)
        raise UsageError(
            f"--listen {spec!r}: a secure router listens on {forms} (TLS with client certificates), "
            "e.g. --listen tls/0.0.0.0:7447"
        )
    parse_endpoint(spec, "--listen")


def check_reachable(spec: str, option: str = "--connect", timeout_s: float = REACH_TIMEOUT_S) -> Endpoint:
    """A syntactically valid endpoint; for TCP-based protocols, something must accept connections there within
    ``timeout_s`` (a router that is still starting gets that long)."""
    ep = parse_endpoint(spec, option)
    if ep.protocol not in ("tcp", "tls", "ws"):
        return ep
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((ep.host, ep.port), timeout=1.0):
                return ep
        except OSError as exc:
            if time.monotonic() >= deadline:
                why = exc.strerror or type(exc).__name__
                raise UsageError(f"{option} {spec}: no router reachable there after {timeout_s:g} s ({why})") from None
            time.sleep(0.2)
