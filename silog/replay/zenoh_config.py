"""Zenoh session settings that keep traffic on this machine unless the user says otherwise.

Multicast scouting is always off; listen and connect endpoints must be TCP on a loopback address
(127.0.0.0/8 or ::1) unless ``allow_network`` is given. A user's JSON5 config file goes through
the same checks, on the endpoints the session will really use: the file's, zenoh's defaults where
the file sets none, or --listen/--connect where given.

Gossip scouting is off too, except for a session that ``gossip``s toward a router the way
rmw_zenoh's sessions do (``replay --ros2``): peers behind an rmw_zenoh router learn each other's
listen locators from it and connect directly, since the router does not forward data between
peers. A locator learnt that way may be off this machine, and zenoh cannot filter them, so
without ``allow_network`` the session never dials one: it autoconnects to nothing and takes a
session id that zenoh orders below any random one, so that rmw_zenoh's peers, which dial the
peers with a smaller id ("greater-zid"), connect to its loopback listen endpoint instead.
"""

from __future__ import annotations

import ipaddress
import json
import re
import secrets
import socket
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import zenoh

DEFAULT_PORT = 7447
# rmw_zenoh's defaults: the router rmw_zenohd listens on, and a node's own listen endpoint.
ROUTER_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
EPHEMERAL_LISTEN = "tcp/127.0.0.1:0"
_ENDPOINT = re.compile(r"^(?P<proto>[a-z]+)/(?P<host>\[[^\]]+\]|[^:/]+):(?P<port>\d+)$")
_ENDPOINT_KEYS = ("listen/endpoints", "connect/endpoints")
# What `silog zenoh doctor` reads back from the config a session is opened with.
_SHARED_MEMORY = "transport/shared_memory/enabled"
REPORTED_KEYS = (
    "mode",
    "scouting/multicast/enabled",
    "scouting/gossip/enabled",
    "scouting/gossip/autoconnect",
    *_ENDPOINT_KEYS,
    _SHARED_MEMORY,
)
# zenoh's errors name the Rust source line that raised them (each nested error its own).
_SOURCE_LOCATION = re.compile(r"\s+at /\S+\.rs:\d+\.?")


class ZenohConfigError(ValueError):
    """A setting that would send traffic off this machine, a malformed endpoint, or a config
    file zenoh cannot read."""


@dataclass(frozen=True)
class ZenohSettings:
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    config_file: Path | None = None
    allow_network: bool = False
    # Zenoh 1.10's shared-memory transport (its default for large messages between processes
    # on one machine) lost messages of a reliable, blocking publisher while the machine was
    # loaded: 3 of 15 runs of 200,000 messages lost 1 to 1,512; with it off, 19 runs lost
    # none. eclipse-zenoh/zenoh#2628 describes the same for a receiver descheduled 100 ms. A
    # replay that loses messages is wrong, so shared memory is opt-in.
    shared_memory: bool = False
    # Gossip scouting toward a router, as rmw_zenoh's sessions do (see the module's docstring).
    gossip: bool = False


def through_router(settings: ZenohSettings) -> ZenohSettings:
    """``settings`` for a session that joins an rmw_zenoh graph as its nodes do: gossip on,
    connected to the router on tcp/127.0.0.1:7447 and listening on an ephemeral loopback port,
    unless --connect, --listen or a config file say otherwise."""
    if settings.config_file is not None:
        return replace(settings, gossip=True)
    return replace(
        settings,
        gossip=True,
        connect=settings.connect or [ROUTER_ENDPOINT],
        listen=settings.listen or [EPHEMERAL_LISTEN],
    )


def describe_zenoh_error(exc: BaseException) -> str:
    """A zenoh error on one line, without Rust source locations; a JSON5 syntax error,
    which zenoh draws over several lines, as its position and message."""
    text = _SOURCE_LOCATION.sub("", str(exc).strip())
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    position = next((line[3:].strip() for line in lines if line.startswith("-->")), None)
    message = next((line[2:].strip() for line in lines if line.startswith("= ")), None)
    if position and message:
        return f"at line:column {position}: {message}"
    return " ".join(lines)


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now (for a self-check's or a
    test's session to listen on)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def check_endpoint(endpoint: str, *, allow_network: bool) -> None:
    match = _ENDPOINT.match(endpoint)
    if match is None:
        raise ZenohConfigError(f"endpoint {endpoint!r} is not like tcp/127.0.0.1:7447")
    if allow_network:
        return
    if match["proto"] != "tcp":
        raise ZenohConfigError(
            f"endpoint {endpoint!r}: only tcp on loopback is allowed without --allow-network"
        )
    host = match["host"].strip("[]")
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if not loopback:
        raise ZenohConfigError(
            f"endpoint {endpoint!r} is not on loopback: refused without --allow-network"
        )


def open_session(settings: ZenohSettings) -> zenoh.Session:
    return zenoh.open(build_config(settings))


def build_config(settings: ZenohSettings) -> zenoh.Config:
    """The session's config: the file (or zenoh's defaults), then peer mode, no multicast,
    gossip only toward a router when asked for, shared memory only when asked for, and
    --listen/--connect over the file's. Without ``allow_network`` every endpoint of the result
    must be tcp on loopback."""
    for endpoint in (*settings.listen, *settings.connect):
        check_endpoint(endpoint, allow_network=settings.allow_network)
    config = _load(settings.config_file) if settings.config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("scouting/multicast/enabled", "false")
    if settings.gossip:
        _gossip_toward_router(config, allow_network=settings.allow_network)
    else:  # never learn about peers other than the ones named here
        config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5(_SHARED_MEMORY, json.dumps(settings.shared_memory))
    if settings.listen or not settings.config_file:
        config.insert_json5("listen/endpoints", json.dumps(settings.listen))
    if settings.connect or not settings.config_file:
        config.insert_json5("connect/endpoints", json.dumps(settings.connect))
    if settings.config_file and not settings.allow_network:
        _check_file_endpoints(config, settings.config_file)
    return config


def _gossip_toward_router(config: zenoh.Config, *, allow_network: bool) -> None:
    """rmw_zenoh's session scouting: gossip to the router only, one hop. With
    ``allow_network`` it also autoconnects as they do (routers always, a peer when its id is the
    smaller); without, it dials nothing gossip names and lets the peers dial it."""
    config.insert_json5("scouting/gossip/enabled", "true")
    config.insert_json5("scouting/gossip/multihop", "false")
    config.insert_json5("scouting/gossip/target", json.dumps({"peer": ["router"]}))
    if allow_network:
        config.insert_json5("scouting/gossip/autoconnect", json.dumps({"peer": ["router", "peer"]}))
        strategy = {"peer": {"to_router": "always", "to_peer": "greater-zid"}}
        config.insert_json5("scouting/gossip/autoconnect_strategy", json.dumps(strategy))
        return
    config.insert_json5("scouting/gossip/autoconnect", json.dumps({"peer": []}))
    if _get(config, "id") is None:  # a file's own id is kept
        config.insert_json5("id", json.dumps(low_session_id()))


def low_session_id() -> str:
    """A session id that zenoh orders below any random one but with odds of 2**-64, so every
    greater-zid peer dials this one, yet unique among replays (64 random bits). Zenoh compares
    ids byte by byte from the least significant, so the low 64 bits are zero and the random
    ones are the high 64."""
    return f"{(secrets.randbelow(2**64 - 1) + 1) << 64:x}"  # no leading zeros, as zenoh wants


def read_back(config: zenoh.Config) -> dict[str, Any]:
    """The REPORTED_KEYS as the config holds them (None for one it does not set)."""
    return {key: _get(config, key) for key in REPORTED_KEYS}


def _load(path: Path) -> zenoh.Config:
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ZenohConfigError(f"{path}: not a Zenoh config: {describe_zenoh_error(exc)}") from None


def _get(config: zenoh.Config, key: str) -> Any:
    try:
        return json.loads(config.get_json(key))
    except (zenoh.ZError, ValueError):  # a key the config does not have
        return None


def _check_file_endpoints(config: zenoh.Config, path: Path) -> None:
    """The endpoints a file-based config ends up with, --listen/--connect applied: where the
    file leaves them to zenoh, its defaults listen on every interface."""
    defaults = zenoh.Config()
    for key in _ENDPOINT_KEYS:
        endpoints = _get(config, key)
        try:
            for endpoint in _flatten(endpoints):
                check_endpoint(str(endpoint).split("#")[0], allow_network=False)
        except ZenohConfigError as exc:
            if endpoints != _get(defaults, key):
                raise ZenohConfigError(f"{path}: {key}: {exc}") from None
            flag = "--" + key.split("/")[0]
            raise ZenohConfigError(
                f"{path} does not set {key}, and zenoh's default "
                f"({', '.join(map(str, _flatten(endpoints)))}) is not tcp on loopback: set "
                f"{key} in the file, or pass {flag} tcp/127.0.0.1:{DEFAULT_PORT}"
            ) from None


def _flatten(endpoints: Any) -> list[Any]:
    if isinstance(endpoints, dict):  # per-mode form: {"router": [...], "peer": [...]}
        return [e for values in endpoints.values() for e in values or []]
    return list(endpoints or [])
