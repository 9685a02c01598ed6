"""The Zenoh implementation of :class:`~server.protocol.bus.Bus`: the only module that imports zenoh.

Defaults keep every byte on loopback: peer mode, listen on ``tcp/127.0.0.1:7447``, multicast and gossip
scouting off, shared memory off. A user who wants more configures endpoints or passes a Zenoh config
file (see docs/deploy.md); the project ships no transport of its own.

A session refuses to listen beyond loopback unless its peers must authenticate (Zenoh user/password or
mutual TLS, the configs in ``config/zenoh/``) or the caller says ``insecure``: an open listener on a network
lets anyone who reaches it command the robot.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import re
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

# Zenoh link protocols that never leave the machine.
_LOCAL_PROTOCOLS = frozenset({"unixsock-stream", "unixpipe"})
# Link protocols whose peers mutual TLS (transport/link/tls) authenticates.
_TLS_PROTOCOLS = frozenset({"tls", "quic"})


class InsecureListenError(ValueError):
    """A session would listen beyond loopback with no peer authentication; the message says why and how."""


def is_loopback_host(host: str) -> bool:
    """``localhost`` or an address in 127.0.0.0/8 or ``::1`` (brackets and an IPv6 zone allowed); a name other
    than ``localhost`` may resolve anywhere, and ``0.0.0.0`` or ``""`` is every interface, so neither is."""
    host = host.strip().removeprefix("[").removesuffix("]").split("%", 1)[0]
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def endpoint_is_loopback(endpoint: str) -> bool:
    """Whether a Zenoh endpoint (``tcp/127.0.0.1:7447``, ``tls/[::1]:7447``, ``unixsock-stream/PATH``) stays on
    this machine."""
    protocol, _, rest = endpoint.partition("/")
    if protocol in _LOCAL_PROTOCOLS:
        return True
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    if address.startswith("["):
        host = address[1:address.find("]")] if "]" in address else address[1:]
    else:
        host = address.rsplit(":", 1)[0]
    return is_loopback_host(host)


def _endpoint_mtls(endpoint: str) -> bool:
    """An endpoint's own ``#enable_mtls=true`` (Zenoh reads link settings after ``#``, ``;``-separated)."""
    _, _, settings = endpoint.partition("#")
    return any(item.strip().lower() == "enable_mtls=true" for item in settings.split(";"))


def unprotected_listeners(endpoints: Sequence[str], *, usrpwd: bool, mtls: bool) -> list[str]:
    """The listen endpoints beyond loopback that no peer authentication protects.

    Args:
        endpoints: Listen endpoints.
        usrpwd: Peers must present a user and password from a dictionary (``transport/auth/usrpwd``), which
            holds on every link.
        mtls: Mutual TLS is on (``transport/link/tls`` ``enable_mtls`` with a root CA), which holds on
            ``tls/`` and ``quic/`` links only: a ``tcp/`` listener beside them is still open.
    """
    if usrpwd:
        return []
    return [e for e in endpoints if not endpoint_is_loopback(e)
            and not (e.partition("/")[0] in _TLS_PROTOCOLS and (mtls or _endpoint_mtls(e)))]


def _get(config: zenoh.Config, key: str) -> object:
    try:
        return json.loads(config.get_json(key))
    except (zenoh.ZError, ValueError):
        return None


def listen_endpoints(config: zenoh.Config) -> list[str]:
    """The endpoints a session with ``config`` listens on (Zenoh allows one list per mode)."""
    endpoints = _get(config, "listen/endpoints")
    if isinstance(endpoints, dict):
        mode = _get(config, "mode") or "peer"
        endpoints = endpoints.get(mode, [])
    return [str(e) for e in endpoints] if isinstance(endpoints, list) else []


def unprotected_listeners_of(config: zenoh.Config) -> list[str]:
    """:func:`unprotected_listeners` of a Zenoh config."""
    usrpwd = bool(_get(config, "transport/auth/usrpwd/dictionary_file"))
    tls = _get(config, "transport/link/tls")
    mtls = isinstance(tls, dict) and tls.get("enable_mtls") is True and bool(
        tls.get("root_ca_certificate") or tls.get("root_ca_certificate_base64"))
    return unprotected_listeners(listen_endpoints(config), usrpwd=usrpwd, mtls=mtls)


def check_listen_security(config: zenoh.Config, *, insecure: bool = False) -> None:
    """Refuses (or with ``insecure``, warns about) listening beyond loopback without authentication.

    Raises:
        InsecureListenError: Naming the endpoints, why, and what to do instead.
    """
    open_ = unprotected_listeners_of(config)
    if not open_:
        return
    if insecure:
        _log.warning("listening on %s without authentication (--insecure): anyone who reaches it can command "
                     "the robot", ", ".join(open_))
        return
    raise InsecureListenError(
        f"refusing to listen on {', '.join(open_)} without authentication: not a loopback address, and the "
        "Zenoh config has neither user/password authentication (transport/auth/usrpwd) nor mutual TLS on a "
        "tls/ endpoint (transport/link/tls enable_mtls), so anyone who reaches it could command the robot. "
        "Use a config from config/zenoh/ (--zenoh-config config/zenoh/robot.json5, or config/zenoh/tls/robot.json5 "
        "with a tls/ endpoint; see docs/deploy.md), listen on 127.0.0.1, or pass --insecure to listen anyway. "
        "(A config file without listen endpoints gets Zenoh's default, every interface.)")


@dataclass(frozen=True)
class ZenohSettings:
    """How a process joins the bus.

    Attributes:
        mode: ``peer`` (default) or ``client`` (through a router); ``None`` keeps the config file's.
        listen: Endpoints to listen on. The robot side listens on :data:`DEFAULT_ENDPOINT`.
        connect: Endpoints to connect to. Remote clients connect to the robot side's endpoint.
        config_file: A Zenoh JSON5 config; applied first, then ``listen``/``connect`` if given.
        insecure: Listen beyond loopback even without peer authentication (:func:`check_listen_security`).
    """

    mode: str | None = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    extra: dict[str, str] = field(default_factory=dict)  # raw insert_json5 overrides, key -> JSON5
    insecure: bool = False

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
    group.add_argument("--insecure", action="store_true",
                       help="listen beyond loopback without authentication (no user/password, no mutual TLS; "
                            "a station: serve its web page beyond loopback, which has none)")
    parser.set_defaults(_zenoh_default_listen=tuple(default_listen),
                        _zenoh_default_connect=tuple(default_connect), _zenoh_parser=parser)


def settings_from_args(args: argparse.Namespace) -> ZenohSettings:
    """Builds :class:`ZenohSettings` from arguments added by :func:`add_zenoh_arguments`; exits through the
    parser's error (status 2, the reason on stderr) for a config Zenoh refuses or an insecure listener."""
    listen = tuple(args.zenoh_listen) if args.zenoh_listen is not None else args._zenoh_default_listen
    connect = tuple(args.zenoh_connect) if args.zenoh_connect is not None else args._zenoh_default_connect
    if args.zenoh_config:
        # With a config file, only explicit endpoint flags override it.
        listen = tuple(args.zenoh_listen or ())
        connect = tuple(args.zenoh_connect or ())
    settings = ZenohSettings(mode=args.zenoh_mode, listen=listen, connect=connect, config_file=args.zenoh_config,
                             insecure=bool(getattr(args, "insecure", False)))
    parser: argparse.ArgumentParser | None = getattr(args, "_zenoh_parser", None)
    try:
        check_listen_security(settings.to_config(), insecure=settings.insecure)
    except InsecureListenError as exc:
        if parser is None:
            raise
        parser.error(str(exc))
    except zenoh.ZError as exc:
        if parser is None:
            raise
        parser.error(f"zenoh config: {exc}")
    return settings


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

    Raises:
        InsecureListenError: If it would listen beyond loopback without authentication, unless
            ``settings.insecure``.
    """

    def __init__(self, settings: ZenohSettings | None = None) -> None:
        self.settings = settings or ZenohSettings()
        zenoh.init_log_from_env_or("error")
        config = self.settings.to_config()
        check_listen_security(config, insecure=self.settings.insecure)
        self._session = zenoh.open(config)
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
