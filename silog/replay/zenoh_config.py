"""Zenoh session settings that keep traffic on this machine unless the user says otherwise.

Multicast scouting is always off; listen and connect endpoints must be TCP on a loopback
address (127.0.0.0/8 or ::1) unless ``allow_network`` is given, and a user's JSON5 config file
goes through the same checks after it is loaded.
"""

from __future__ import annotations

import ipaddress
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

DEFAULT_PORT = 7447
_ENDPOINT = re.compile(r"^(?P<proto>[a-z]+)/(?P<host>\[[^\]]+\]|[^:/]+):(?P<port>\d+)$")


class ZenohConfigError(ValueError):
    """A setting that would send traffic off this machine, or a malformed endpoint."""


@dataclass(frozen=True)
class ZenohSettings:
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    config_file: Path | None = None
    allow_network: bool = False

    def effective(self) -> dict[str, object]:
        """What the session will be opened with (for `silog zenoh doctor`)."""
        return {
            "mode": "peer",
            "scouting/multicast/enabled": False,
            "scouting/gossip/enabled": False,
            "listen/endpoints": self.listen,
            "connect/endpoints": self.connect,
            "config_file": str(self.config_file) if self.config_file else None,
            "allow_network": self.allow_network,
        }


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
    for endpoint in (*settings.listen, *settings.connect):
        check_endpoint(endpoint, allow_network=settings.allow_network)
    config = (
        zenoh.Config.from_file(str(settings.config_file))
        if settings.config_file
        else zenoh.Config()
    )
    if settings.config_file and not settings.allow_network:
        _check_file_endpoints(config)
    config.insert_json5("mode", json.dumps("peer"))
    # Never multicast, and never learn about peers other than the ones named here.
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    if settings.listen or not settings.config_file:
        config.insert_json5("listen/endpoints", json.dumps(settings.listen))
    if settings.connect or not settings.config_file:
        config.insert_json5("connect/endpoints", json.dumps(settings.connect))
    return config


def _check_file_endpoints(config: zenoh.Config) -> None:
    for key in ("listen/endpoints", "connect/endpoints"):
        try:
            endpoints = json.loads(config.get_json(key))
        except (zenoh.ZError, ValueError):  # a key the file does not set
            continue
        if isinstance(endpoints, dict):  # per-mode form: {"router": [...], "peer": [...]}
            endpoints = [e for values in endpoints.values() for e in values]
        for endpoint in endpoints or []:
            check_endpoint(str(endpoint).split("#")[0], allow_network=False)
