"""Mutual TLS and per-node access control for the swarm, generated from the key scheme (one source of truth).

Every link is TLS with client certificates (``enable_mtls``); a node's identity is its certificate's common name
(``world``, ``channel``, ``base``, ``recorder``, ``robot-<j>``). The router denies by default and allows, per
identity, exactly what the role does: put on its own keys, subscribe to its inputs, declare its own liveliness token.
Zenoh's router checks each direction of a hop, so every role also gets egress permission for what it receives.

Threat model (see also README):
* an outsider on the network without a certificate signed by the swarm's CA cannot complete the TLS handshake, so it
  can neither read nor inject anything; it can still load or block the network (TCP denial of service);
* a compromised robot j can publish only robot j's keys (its outbox ``tx/j``, ``report/j``, ``event/j``, its token
  ``alive/j``) and read only its inputs (``tick``, ``rx/j``, ``event/world``): it can lie about its own measurements
  and position — and so bias the estimate, within what the filter's noise model trusts — but cannot speak for another
  robot, the base, the world or the channel proxy, nor read other robots' inboxes. Every node also checks that a
  message's sender matches its key, which catches a forgery the router missed. A robot's certificate already names
  its id, so a secure robot starts with ``--id j`` and never claims one: no robot may issue ``claim/*`` queries (a
  claim could take another robot's id from the world) nor receive their replies, and only the world answers them.

The development CA's key signs nothing after the certificates of a run are made, so :func:`make_certs` deletes it
(``commnav up --secure`` and ``commnav secure-config --make-certs``); ``make-certs.sh`` run by hand keeps it for
signing more certificates into the same folder: keep that folder offline, away from the nodes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from commnav_swarm.bus.endpoints import check_secure_listen
from commnav_swarm.errors import CommnavError, UsageError
from commnav_swarm.protocol import keyspace
from commnav_swarm.protocol.keys import BASE, CHANNEL, RECORDER, SUPERVISOR, WORLD, Keys, robot_node
from commnav_swarm.protocol.names import role_of
from commnav_swarm.scenario import MAX_ROBOTS

CA = "ca.crt"
CA_KEY = "ca.key"


class CertificatesFailed(CommnavError):
    """The development-PKI script failed (e.g. openssl is missing); the message is its own last line (exit 1)."""

    exit_code = 1


def check_robots(robots: int) -> int:
    """``robots`` if a swarm can have that many (1 … :data:`~commnav_swarm.scenario.MAX_ROBOTS`), else a
    UsageError naming ``--robots``: each robot gets a certificate, a key and its access-control rules."""
    if not 1 <= robots <= MAX_ROBOTS:
        raise UsageError(f"--robots must be 1 to {MAX_ROBOTS} (the most robots a scenario holds), not {robots}")
    return robots


def check_profile(listen: list[str], swarm: str, robots: int) -> None:
    """A UsageError naming the option for what :func:`write_profile` would write wrong: a swarm name that is not
    one key chunk, a robot count out of range, a listener that is not a TLS endpoint
    (:data:`~commnav_swarm.bus.endpoints.TLS_PROTOCOLS`)."""
    Keys(swarm)
    check_robots(robots)
    for spec in listen:
        check_secure_listen(spec)


def check_certs_folder(out: Path) -> None:
    """A UsageError if :func:`make_certs` cannot sign into ``out``: it holds a CA certificate without the CA's key
    (deleted after the last certificates were made), so new certificates could not join that CA's swarm."""
    if (out / CA).is_file() and not (out / CA_KEY).exists():
        raise UsageError(
            f"--make-certs {out}: it holds {CA} but not {CA_KEY}, the key that signs new certificates "
            "(deleted after they were made); choose a new folder"
        )


def identity(node: str) -> str:
    """The certificate common name of a node: ``robot-<j>`` for robot j, else the node's name."""
    return f"robot-{node}" if node.isdigit() else node


def _role_keys(keys: Keys, node: str) -> dict[str, list[str]]:
    """What a node publishes, subscribes to, which liveliness tokens it watches and which queries it answers —
    all read off the protocol table (:mod:`commnav_swarm.protocol.keyspace`)."""
    role = role_of(node)
    absolute = lambda patterns: [f"{keys.prefix}/{p}" for p in patterns]  # noqa: E731
    return {
        "put": absolute(keyspace.publications(role, node)),
        "sub": absolute(keyspace.subscriptions(role, node)),
        "watch": [keys.alive_all] if role in keyspace.token_watchers() else [],
        "serve": absolute([q for q, server in keyspace.query_servers().items() if server == role]),
    }


def access_control(swarm: str, robots: int, extra_readers: tuple[str, ...] = ("supervisor",)) -> dict[str, Any]:
    """The router's ``access_control`` section: default deny, one policy per node identity.

    ``extra_readers``: identities allowed to watch everything without publishing (the supervisor's monitor).
    """
    keys = Keys(swarm)
    nodes = [WORLD, CHANNEL, BASE, RECORDER, *(robot_node(j) for j in range(robots))]
    rules, subjects, policies = [], [], []

    def rule(rid: str, messages: list[str], flow: str, exprs: list[str]) -> str:
        rules.append({"id": rid, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": exprs})
        return rid

    for node in nodes:
        who = identity(node)
        k = _role_keys(keys, node)
        ids = [
            rule(f"{who}-publish", ["put", "delete"], "ingress", k["put"]),
            rule(f"{who}-subscribe", ["declare_subscriber"], "ingress", k["sub"]),
            rule(f"{who}-receive", ["put", "delete"], "egress", k["sub"]),
            rule(f"{who}-token", ["liveliness_token"], "ingress", [keys.alive(node)]),
        ]
        if k["watch"]:
            ids.append(
                rule(f"{who}-watch", ["declare_liveliness_subscriber", "liveliness_query"], "ingress", k["watch"])
            )
            ids.append(rule(f"{who}-see-tokens", ["liveliness_token"], "egress", k["watch"]))
        if k["serve"]:
            ids.append(rule(f"{who}-serve", ["declare_queryable", "reply"], "ingress", k["serve"]))
            ids.append(rule(f"{who}-queries", ["query"], "egress", k["serve"]))
        subjects.append({"id": who, "cert_common_names": [who]})
        policies.append({"rules": ids, "subjects": [who]})
    for who in extra_readers:
        ids = [
            rule(
                f"{who}-subscribe",
                ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                "ingress",
                [keys.everything],
            ),
            rule(f"{who}-receive", ["put", "delete", "liveliness_token"], "egress", [keys.everything]),
            rule(f"{who}-token", ["liveliness_token"], "ingress", [keys.supervisor]),
        ]
        subjects.append({"id": who, "cert_common_names": [who]})
        policies.append({"rules": ids, "subjects": [who]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_config(certs: Path, listen: list[str], swarm: str, robots: int) -> dict[str, Any]:
    """A router configuration: TLS listeners requiring client certificates, and the access control above."""
    return {
        "mode": "router",
        "listen": {"endpoints": listen},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(certs / CA),
                    "listen_private_key": str(certs / "router.key"),
                    "listen_certificate": str(certs / "router.crt"),
                    "enable_mtls": True,
                }
            }
        },
        "access_control": access_control(swarm, robots),
    }


def client_config(certs: Path, who: str) -> dict[str, Any]:
    """A node's configuration: its certificate and the CA that signed the router's (endpoints come from --connect)."""
    return {
        "mode": "client",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(certs / CA),
                    "connect_private_key": str(certs / f"{who}.key"),
                    "connect_certificate": str(certs / f"{who}.crt"),
                    "enable_mtls": True,  # without it the client sends no certificate and is refused
                }
            }
        },
    }


def identities(robots: int) -> list[str]:
    """Every client identity of a swarm of ``robots`` robots (the router's is ``router``)."""
    return [WORLD, CHANNEL, BASE, RECORDER, SUPERVISOR, *(identity(robot_node(j)) for j in range(robots))]


def check_certs(certs: Path, robots: int, option: str = "--certs") -> None:
    """Raise UsageError (one line, naming ``option``) unless ``certs`` is a folder holding the CA certificate and the
    certificate and key of the router and of every identity of a ``robots``-robot swarm (what make-certs.sh makes)."""
    if not certs.is_dir():
        raise UsageError(f"{option} {certs}: {'not a folder' if certs.exists() else 'no such folder'}")
    needed = [CA, *(f"{who}.{ext}" for who in ["router", *identities(robots)] for ext in ("crt", "key"))]
    missing = [name for name in needed if not (certs / name).is_file()]
    if missing:
        more = f" and {len(missing) - 1} more" if len(missing) > 1 else ""
        raise UsageError(
            f"{option} {certs}: {missing[0]}{more} missing (make-certs.sh DIR {robots} makes every certificate)"
        )


def profile_files(robots: int) -> list[str]:
    """The names of the files :func:`write_profile` writes for a swarm of ``robots`` robots."""
    return ["router.json5", *(f"{who}.json5" for who in identities(robots))]


def write_profile(out: Path, certs: Path, listen: list[str], swarm: str, robots: int) -> dict[str, Path]:
    """Write ``router.json5`` and ``<identity>.json5`` for every node into ``out``; return them by identity.

    Checked first (:func:`check_profile`), so a bad option writes nothing."""
    check_profile(listen, swarm, robots)
    out.mkdir(parents=True, exist_ok=True)
    files = {"router": out / "router.json5"}
    files["router"].write_text(json.dumps(router_config(certs, listen, swarm, robots), indent=2) + "\n")
    for who in identities(robots):
        files[who] = out / f"{who}.json5"
        files[who].write_text(json.dumps(client_config(certs, who), indent=2) + "\n")
    return files


def make_certs(out: Path, robots: int, extra_san: str = "", keep_ca_key: bool = False) -> None:
    """Run the development-PKI script (docker/secure/make-certs.sh, shipped inside the package as well).

    Unless ``keep_ca_key``, the CA's private key (and its serial file) is deleted once every certificate is signed:
    what remains can join this swarm's router but cannot mint another identity. ``robots`` and the folder are checked
    first (:func:`check_robots`, :func:`check_certs_folder`); a failing script is one :class:`CertificatesFailed`.
    """
    import subprocess
    from importlib import resources

    check_robots(robots)
    check_certs_folder(out)
    script = resources.files("commnav_swarm").joinpath("make-certs.sh")
    done = subprocess.run(
        ["bash", str(script), str(out), str(robots), extra_san], capture_output=True, text=True, timeout=120
    )
    if done.returncode != 0:
        said = [line for line in done.stderr.splitlines() if line.strip()]
        why = said[-1].strip() if said else f"exit code {done.returncode}"
        raise CertificatesFailed(f"could not make the certificates in {out}: {why}")
    if not keep_ca_key:
        for name in (CA_KEY, "ca.srl"):
            (out / name).unlink(missing_ok=True)
