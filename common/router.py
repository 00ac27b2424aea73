"""The Zenoh router (``asv run router``): Zenoh's router mode in this process.

DESIGN "Bus, deployment": one router on the Atom; every service connects to it
as a client. It listens on ``tcp/127.0.0.1:7447`` by default (loopback only;
a real boat adds its Ethernet and Wi-Fi addresses: ``--listen`` once per endpoint, the
stack file's ``[stack] listen``, ``common/stacks/atom.toml``) and publishes its own
``health/router`` heartbeat like every service; under systemd it notifies readiness and
its watchdog with that heartbeat (``common.service``, ``common.sdnotify``).
"""

from __future__ import annotations

import sys
from argparse import Namespace
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.bus import DEFAULT_ROUTER, BusConfig
from common.service import Service, ServiceConfig, run_service, service_argparser


def _router_bus() -> BusConfig:
    return BusConfig(mode="router", listen=[DEFAULT_ROUTER])


@dataclass
class RouterConfig(ServiceConfig):
    """Router settings: the ``[bus]`` section's ``listen`` endpoints matter most."""

    bus: BusConfig = field(default_factory=_router_bus)


class RouterNode(Service):
    """Zenoh router with a heartbeat reporting how many Zenoh peers/routers it links."""

    name = "router"
    Config = RouterConfig

    def setup(self) -> None:
        self.timer(1.0, self.watch_links, main=True)

    def watch_links(self) -> None:
        self.counters["zenoh_links"] = sum(1 for _ in self.bus.peers())


def main(argv: list[str] | None = None) -> int:
    ap = service_argparser("router", "Zenoh router (router mode) for the ASV bus")
    ap.add_argument(
        "--listen",
        action="append",
        default=None,
        help=f"endpoint to listen on (repeatable; default {DEFAULT_ROUTER})",
    )

    ap.add_argument(
        "--auth-dictionary",
        default=None,
        metavar="FILE",
        help="user:password lines: only these clients may connect (common.acl)",
    )
    ap.add_argument(
        "--acl", default=None, metavar="FILE", help="Zenoh access_control JSON (common.acl)"
    )

    def overrides(args: Namespace) -> dict[str, Any]:
        # Only what was asked for: the listen default (RouterConfig.bus) stays otherwise.
        bus: dict[str, Any] = {"listen": args.listen} if args.listen else {}
        if args.auth_dictionary:
            bus["auth_dictionary"] = str(Path(args.auth_dictionary).resolve())
        if args.acl:
            bus["acl_file"] = str(Path(args.acl).resolve())
        return {"bus": bus} if bus else {}

    return run_service(RouterNode, argv, ap, overrides)


if __name__ == "__main__":
    sys.exit(main())
