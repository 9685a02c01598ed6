"""The Zenoh implementation of :class:`~server.protocol.bus.Bus`: the only module that imports zenoh.

Defaults keep every byte on loopback: peer mode, listen on ``tcp/127.0.0.1:7447``, multicast and gossip
scouting off, shared memory off. A user who wants more configures endpoints or passes a Zenoh config
file (see docs/deploy.md); the project ships no transport of its own.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from server.protocol.bus import Bus, Request, Sample, Subscription, settle
from server.protocol.errors import BusTimeout

_log = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass(frozen=True)
class ZenohSettings:
    """How a process joins the bus.

    Attributes:
        mode: ``peer`` (default) or ``client`` (through a router); ``None`` keeps the config file's.
        listen: Endpoints to listen on. The robot side listens on :data:`DEFAULT_ENDPOINT`.
        connect: Endpoints to connect to. Remote clients connect to the robot side's endpoint.
        config_file: A Zenoh JSON5 config; applied first, then ``listen``/``connect`` if given.
    """

    mode: str | None = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    extra: dict[str, str] = field(default_factory=dict)  # raw insert_json5 overrides, key -> JSON5

    def to_config(self) -> zenoh.Config:
        if self.config_file:
            config = zenoh.Config.from_file(str(Path(self.config_file)))
        else:
            config = zenoh.Config()
            # Zenoh's own defaults listen on every interface and scout by UDP multicast; we never
            # want that unless the user's config file asks for it.
            config.insert_json5("scouting/multicast/enabled", "false")
            config.insert_json5("scouting/gossip/enabled", "false")
            config.insert_json5("transport/shared_memory/enabled", "false")
            config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
            config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.mode is not None or not self.config_file:
            config.insert_json5("mode", json.dumps(self.mode or "peer"))
        if self.config_file and self.listen:
            config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if self.config_file and self.connect:
            config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        for key, value in self.extra.items():
            config.insert_json5(key, value)
        return config


def add_zenoh_arguments(parser: argparse.ArgumentParser, *, default_listen: Sequence[str] = (),
                        default_connect: Sequence[str] = ()) -> None:
    """Adds ``--zenoh-listen``, ``--zenoh-connect``, ``--zenoh-mode`` and ``--zenoh-config``."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT", default=None,
                       help=f"endpoint to listen on (repeatable; default {list(default_listen) or 'none'})")
    group.add_argument("--zenoh-connect", "--connect", dest="zenoh_connect", action="append",
                       metavar="ENDPOINT", default=None,
                       help=f"endpoint to connect to (repeatable; default {list(default_connect) or 'none'})")
    group.add_argument("--zenoh-mode", choices=("peer", "client"), default=None,
                       help="Zenoh mode (default: the config file's, else peer)")
    group.add_argument("--zenoh-config", metavar="FILE", default=None,
                       help="Zenoh JSON5 config file (its scouting settings are used as written)")
    parser.set_defaults(_zenoh_default_listen=tuple(default_listen),
                        _zenoh_default_connect=tuple(default_connect))


def settings_from_args(args: argparse.Namespace) -> ZenohSettings:
    """Builds :class:`ZenohSettings` from arguments added by :func:`add_zenoh_arguments`."""
    listen = tuple(args.zenoh_listen) if args.zenoh_listen is not None else args._zenoh_default_listen
    connect = tuple(args.zenoh_connect) if args.zenoh_connect is not None else args._zenoh_default_connect
    if args.zenoh_config:
        # With a config file, only explicit endpoint flags override it.
        listen = tuple(args.zenoh_listen or ())
        connect = tuple(args.zenoh_connect or ())
    return ZenohSettings(mode=args.zenoh_mode, listen=listen, connect=connect, config_file=args.zenoh_config)


class _ZenohSubscription(Subscription):
    def __init__(self, handle: zenoh.Subscriber | zenoh.Queryable) -> None:
        self._handle = handle
        self._closed = False

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._handle.undeclare()
            except zenoh.ZError:  # the session was closed first
                pass


class ZenohBus(Bus):
    """A :class:`Bus` over one Zenoh session.

    Args:
        settings: How to join; defaults to a loopback peer that listens nowhere and connects nowhere.
    """

    def __init__(self, settings: ZenohSettings | None = None) -> None:
        self.settings = settings or ZenohSettings()
        zenoh.init_log_from_env_or("error")
        self._session = zenoh.open(self.settings.to_config())
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._lock = threading.Lock()
        self._subs: list[_ZenohSubscription] = []
        self._closed = False

    @property
    def session(self) -> zenoh.Session:
        return self._session

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        with self._lock:
            if self._closed:
                return
            pub = self._publishers.get(key)
            if pub is None:
                # DROP: a slow subscriber must never stall the sim loop; telemetry is latest-wins.
                pub = self._session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.DROP, express=True
                )
                self._publishers[key] = pub
        pub.put(payload, attachment=attachment)

    def subscribe(self, key_expr: str, callback: Callable[[Sample], None]) -> Subscription:
        def on_sample(sample: zenoh.Sample) -> None:
            attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
            try:
                callback(Sample(str(sample.key_expr), sample.payload.to_bytes(), attachment))
            except Exception:  # a subscriber bug must not kill Zenoh's callback thread
                _log.exception("subscriber callback on %s failed", key_expr)

        return self._track(self._session.declare_subscriber(key_expr, on_sample))

    def serve(self, key_expr: str, callback: Callable[[Request], None]) -> Subscription:
        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            key = str(query.key_expr)

            def respond(data: bytes) -> None:
                try:
                    query.reply(key, data)
                finally:
                    query.drop()  # finalises the query so the requester stops waiting

            try:
                callback(Request(key, payload, respond, query.drop))
            except Exception:
                _log.exception("server callback on %s failed", key_expr)

        return self._track(self._session.declare_queryable(key_expr, on_query))

    def request_async(self, key: str, payload: bytes = b"", timeout: float = 2.0) -> Future[bytes]:
        future: Future[bytes] = Future()

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                settle(future, reply.ok.payload.to_bytes())
            else:
                settle(future, error=BusTimeout(f"error reply on {key!r}: {reply.err.payload.to_string()}"))

        def on_done() -> None:
            settle(future, error=BusTimeout(f"no reply on {key!r} within {timeout} s"))

        try:
            self._session.get(
                key,
                zenoh.handlers.Callback(on_reply, on_done),
                payload=payload,
                timeout=timeout,
                # Every matching server sees the request; all but the addressee decline, so the
                # requester still gets exactly one reply, and gets it as soon as it is sent.
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
            )
        except zenoh.ZError as exc:
            settle(future, error=BusTimeout(f"request on {key!r} failed: {exc}"))
        return future

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            subs, self._subs = self._subs, []
            pubs, self._publishers = list(self._publishers.values()), {}
        for sub in subs:
            sub.close()
        for pub in pubs:
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
        self._session.close()

    def _track(self, handle: zenoh.Subscriber | zenoh.Queryable) -> Subscription:
        sub = _ZenohSubscription(handle)
        with self._lock:
            self._subs.append(sub)
        return sub
