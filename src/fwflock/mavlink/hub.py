"""One MAVLink endpoint that carries a whole squad, as a router does: :class:`Hub`.

In the field, a companion often hears the other aircraft through one link that carries them all: a
telemetry mesh, or a router (mavlink-router, MAVProxy's ``--out``) that merges every vehicle's
stream onto one UDP port. ``fwflock sitl --hub`` offers such an endpoint beside each vehicle's own:
one ``udpin:`` port on which every vehicle sends with its own system id, to every client that has
spoken (pymavlink's ``udpin`` keeps each client address), and whose incoming messages go to the
vehicle they are addressed to (``target_system``; 0 or none: every vehicle). The companions read it
with ``SYSID@CONN`` (:func:`fwflock.mavlink.link.open_links`).

A vehicle's :class:`HubPort` stands in for a pymavlink connection on :class:`~fwflock.mavlink.vehicle.SimVehicle`'s
side: ``mav`` (an encoder with the vehicle's ids, signing with the hub's key), ``recv_msg()`` and
``close()``. Each port keeps its own stream rates, as the vehicle's other endpoints do.
"""

from __future__ import annotations

from collections import deque

from fwflock.config import ConfigError


class Hub:
    """``url`` (``udpin:HOST:PORT``) shared by every vehicle; ``key`` signs and checks as each vehicle does."""

    def __init__(self, url: str, key: bytes | None = None) -> None:
        from fwflock.mavlink.vehicle import _refuse_unsigned, require_pymavlink

        mavutil = require_pymavlink()
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=0, source_component=1, dialect="ardupilotmega")
        except OSError as e:
            raise ConfigError(f"hub: cannot open {url}: {e.strerror or e}") from None
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=_refuse_unsigned)
        self.ports: dict[int, HubPort] = {}
        self.companions: set[int] = set()  # system ids whose companion (a HEARTBEAT of that id) has spoken
        self.closed = False

    def port(self, sysid: int) -> HubPort:
        """Vehicle ``sysid``'s side of the hub."""
        self.ports[sysid] = HubPort(self, sysid)
        return self.ports[sysid]

    def pump(self) -> None:
        """Read what arrived and hand each message to the vehicles it is for."""
        while (msg := self.conn.recv_msg()) is not None:
            to = getattr(msg, "target_system", 0)
            if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() in self.ports:
                self.companions.add(msg.get_srcSystem())  # a companion shares its vehicle's system id
            for sysid, port in self.ports.items():
                if to in (0, sysid):
                    port.inbox.append(msg)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.conn.close()


class HubPort:
    """One vehicle on a :class:`Hub`, with the parts of a pymavlink connection that the vehicle uses."""

    def __init__(self, hub: Hub, sysid: int) -> None:
        self.hub = hub
        self.inbox: deque = deque()
        self.mav = type(hub.conn.mav)(hub.conn, srcSystem=sysid, srcComponent=1)
        self.mav.signing = hub.conn.mav.signing  # one signing state for the link

    def recv_msg(self):
        if not self.inbox:
            self.hub.pump()
        return self.inbox.popleft() if self.inbox else None

    def close(self) -> None:
        self.hub.close()


__all__ = ["Hub", "HubPort"]
