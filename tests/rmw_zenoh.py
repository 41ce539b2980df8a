"""rmw_zenoh's standard deployment on loopback, for the router tests: a router configured as
``rmw_zenohd``'s default and peers configured as a node's default session.

The settings are copied from rmw_zenoh's own files, not from silog's (ros2/rmw_zenoh
``rmw_zenoh_cpp/config/DEFAULT_RMW_ZENOH_ROUTER_CONFIG.json5`` and
``DEFAULT_RMW_ZENOH_SESSION_CONFIG.json5``), with one change each to stay on loopback: the router
listens on ``tcp/127.0.0.1:<free port>`` instead of ``tcp/[::]:7447``, and a node connects to that
port and listens on ``tcp/127.0.0.1:0`` (rmw_zenoh: ``tcp/localhost:0``).

``python -m tests.rmw_zenoh router ENDPOINT`` runs the router; ``python -m tests.rmw_zenoh trap
ENDPOINT`` runs a peer with the smallest session id that dials nobody: every peer that learns its
locator by gossip and autoconnects dials it, and it prints the ids of those that did.
"""

from __future__ import annotations

import json
import select
import sys
from typing import Any

import zenoh

_NO_MULTICAST = {"enabled": False}
# Both files: gossip to the router only (a router: to routers and peers), one hop.
_GOSSIP = {
    "enabled": True,
    "multihop": False,
    "target": {"router": ["router", "peer"], "peer": ["router"]},
    "autoconnect": {"router": [], "peer": ["router", "peer"]},
}
_TIMESTAMPS = {"enabled": {"router": True, "peer": True, "client": True}}
# Below every other session id: zenoh compares ids byte by byte from the least significant.
TRAP_ID = "1"


def router_config(endpoint: str) -> dict[str, Any]:
    """DEFAULT_RMW_ZENOH_ROUTER_CONFIG.json5's routing and scouting, listening on ``endpoint``."""
    return {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "connect": {"endpoints": []},
        "scouting": {
            "multicast": _NO_MULTICAST,
            "gossip": {
                **_GOSSIP,
                "autoconnect_strategy": {"router": {"to_router": "always", "to_peer": "always"}},
            },
        },
        "timestamping": _TIMESTAMPS,
        # Since rmw_zenoh#341 the router does not forward data between peers: they connect to
        # each other directly, over the locators they learn from it by gossip.
        "routing": {"router": {"peers_failover_brokering": False}},
    }


def session_config(router: str) -> dict[str, Any]:
    """DEFAULT_RMW_ZENOH_SESSION_CONFIG.json5's routing and scouting, connected to ``router``."""
    return {
        "mode": "peer",
        "connect": {"endpoints": [router]},
        "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
        "scouting": {
            "multicast": _NO_MULTICAST,
            "gossip": {
                **_GOSSIP,
                # A peer dials another peer only when its own id is the greater.
                "autoconnect_strategy": {"peer": {"to_router": "always", "to_peer": "greater-zid"}},
            },
        },
        "timestamping": _TIMESTAMPS,
        "routing": {"peer": {"mode": "peer_to_peer"}},
        "transport": {"shared_memory": {"enabled": False}},  # as silog's sessions
    }


def trap_config(router: str) -> dict[str, Any]:
    """A node's session with the smallest id, that autoconnects to no one."""
    config = session_config(router)
    config["id"] = TRAP_ID
    config["scouting"]["gossip"]["autoconnect"] = {"peer": []}
    return config


def open_config(config: dict[str, Any]) -> zenoh.Session:
    return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))


def main(argv: list[str]) -> int:
    role, endpoint = argv
    config = router_config(endpoint) if role == "router" else trap_config(endpoint)
    session = open_config(config)
    print("ready", flush=True)
    seen: set[str] = set()
    while not select.select([sys.stdin], [], [], 0.05)[0]:  # until the test closes stdin
        seen.update(str(zid) for zid in session.info.peers_zid())
    session.close()
    print(json.dumps(sorted(seen)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
