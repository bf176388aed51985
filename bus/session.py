"""Opening Zenoh sessions from configuration.

Defaults are safe for a laptop, a CI box and the robot alike: peer mode, multicast scouting off, every
endpoint on loopback. Nodes find each other through one hub endpoint (`hub`): the node started with
`role="hub"` listens on it and everybody else connects to it; every session also listens on an ephemeral
loopback port so that gossip (which travels only over these links, never multicast) can build a full mesh.
Several hosts: set `listen`/`connect` to real interfaces and add TLS, user/password authentication and access
control (`access_control`, Zenoh's own JSON policy), all from the config file.

Zenoh's runtime does not survive os.fork(): a process forked (multiprocessing's default 'fork' start method
on Linux) from one that has opened a session gets one clear BusStartError when it tries to open its own, and
never touches the inherited copies (blightscout starts its processes with 'spawn').

Every session opened here is tracked: `close_all_sessions()` closes the ones still open (the pytest plugin
calls it and fails the test that leaked one — an open session with a Python callback hangs the interpreter at
exit), and a CPython pre-shutdown hook closes them before non-daemon threads are joined.
"""
from __future__ import annotations

import atexit
import json
import os
import tempfile
import threading
from dataclasses import dataclass, field
from typing import Any, Literal

import zenoh

from bus import heap, shm

# not Zenoh's usual 7447: on a ROS 2 machine rmw_zenoh's router (rmw_zenohd) owns 7447 on every interface, and our
# bus must neither take its port nor join it (README "ROS 2, live")
DEFAULT_HUB = "tcp/127.0.0.1:7448"

#: How long a blocking (reliable) put may wait for room in a link's send queue before Zenoh closes that whole
#: link (transport/link/tx/queue/congestion_control/block/wait_before_close). Zenoh's default is 5 s: on a busy
#: machine a subscriber that is alive but starved of CPU (load 15-37 on 2 cores) does not drain a triggered
#: capture's few MB within 5 s, and Zenoh then CLOSES the link to it: that put's and the following messages on
#: the link are lost, queries in flight over it are never answered, and the peer only comes back when it
#: reconnects. The camera service saw that as a capture request nobody answered (issue 32). A slow peer now
#: only makes the put slower. Still bounded: measured with Zenoh 1.10, a put blocked on a peer whose lease
#: expired meanwhile (frozen > 10 s) is not released by the lease, so it returns after this bound. Seconds.
BLOCK_WAIT_BEFORE_CLOSE_S = 60.0


@dataclass
class TlsConfig:
    """TLS for `tls/...` endpoints (several hosts). Paths to PEM files."""
    root_ca_certificate: str = ""
    listen_certificate: str = ""
    listen_private_key: str = ""
    connect_certificate: str = ""
    connect_private_key: str = ""
    enable_mtls: bool = False


ENV_USER = "BLIGHTSCOUT_BUS_USER"
ENV_PASSWORD = "BLIGHTSCOUT_BUS_PASSWORD"


@dataclass
class AuthConfig:
    """User/password authentication (`transport/auth/usrpwd`).

    Fields:
        user: the user name; empty: $BLIGHTSCOUT_BUS_USER.
        password: a secret: prefer $BLIGHTSCOUT_BUS_PASSWORD or `password_file`. Given here (or with
            --set bus.auth.password=...) it still works, but it is never written back: the resolved config
            (config.toml, recordings) leaves it out, and it never appears in a repr or a log line.
        password_file: a file holding the password (first line; the usual way to hand secrets to a service).
        dictionary_file: `user:password` lines, on the listening side (the hub checks joiners against it).
            Empty with a user and password set (the environment or this section): the session accepts exactly
            its own credentials (a private dictionary file, readable by this user only, written for the
            session's open and removed right after), so a single-host run's hub admits its own nodes.
    Precedence: `password`, then $BLIGHTSCOUT_BUS_PASSWORD, then `password_file`. A user without a password
    (or a password without a user) is refused with one line naming the missing setting.
    """
    user: str = ""
    password: str = field(default="", repr=False, metadata={"secret": True})
    password_file: str = ""
    dictionary_file: str = ""

    def __post_init__(self) -> None:
        if self.password_file and not os.access(self.password_file, os.R_OK):
            raise ValueError(f"password_file: cannot read {self.password_file}")

    def credentials(self) -> tuple[str, str]:
        """(user, password) after the environment and the password file."""
        user = self.user or os.environ.get(ENV_USER, "")
        password = self.password or os.environ.get(ENV_PASSWORD, "")
        if not password and self.password_file:
            try:
                with open(self.password_file, encoding="utf-8") as f:
                    password = f.readline().strip()
            except OSError as e:
                raise ValueError(f"password_file: cannot read {self.password_file}: {e.strerror}") from None
        return user, password

    @property
    def configured(self) -> bool:
        return bool(self.credentials()[0] or self.dictionary_file)


@dataclass
class BusConfig:
    """How a node joins the bus.

    Fields:
        robot: the robot's name, the second segment of every key (`blightscout/<robot>/...`).
        mode: Zenoh mode: "peer" (default), "client" (needs a router) or "router".
        hub: the endpoint the hub listens on and every other node connects to (7448, beside ROS 2's 7447).
        listen: extra endpoints to listen on (default: an ephemeral loopback port, for the gossip mesh).
        connect: extra endpoints to connect to.
        shared_memory: Zenoh's same-host shared memory: the session takes shared-memory buffers, and this
            process's publishers put payloads of 64 KiB and more (images, clouds) from a buffer of its pool
            (bus/shm.py), so local subscribers get them without a socket copy each (1440x1080 rgb8 back to back:
            README "What it costs"); peers without it get ordinary copies. Off: every payload over the socket.
        shared_memory_pool_mb: the size of that pool in MiB (a full pool sends over the socket, never blocks).
        connect_retry_ms: (initial, max) reconnect period, so that start order does not matter.
        connect_timeout_s: a member that cannot join the hub within this fails with one line.
        tls, auth: see their classes. access_control: Zenoh `access_control` JSON (dict), or empty.
    """
    robot: str = "sim"
    mode: Literal["peer", "client", "router"] = "peer"
    hub: str = DEFAULT_HUB
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    connect: list[str] = field(default_factory=list)
    shared_memory: bool = True
    shared_memory_pool_mb: int = shm.DEFAULT_POOL_MB
    connect_retry_ms: tuple[int, int] = (100, 500)
    connect_timeout_s: float = 2.0
    tls: TlsConfig = field(default_factory=TlsConfig)
    auth: AuthConfig = field(default_factory=AuthConfig)
    access_control: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"mode: must be peer, client or router, got {self.mode!r}")
        for ep in [self.hub, *self.listen, *self.connect]:
            if "/" not in ep:
                raise ValueError(f"endpoint {ep!r}: must look like tcp/127.0.0.1:7447")
            port = ep.split("/", 1)[1].split("#")[0].split("?")[0].rpartition(":")[2]
            if port.isdigit() and not 0 <= int(port) <= 65535:
                raise ValueError(f"endpoint {ep!r}: port {port} is out of range 0-65535")
        lo, hi = self.connect_retry_ms
        if not 0 < lo <= hi:
            raise ValueError(f"connect_retry_ms: must be 0 < initial <= max, got {self.connect_retry_ms}")
        if self.connect_timeout_s <= 0:
            raise ValueError(f"connect_timeout_s: must be > 0, got {self.connect_timeout_s}")
        if self.shared_memory_pool_mb <= 0:
            raise ValueError(f"shared_memory_pool_mb: must be > 0, got {self.shared_memory_pool_mb}")


#: own-credentials dictionary files written by zenoh_config, by id() of the zenoh.Config that names them;
#: open_session removes its config's file once the session is open (Zenoh reads it at open), exit the rest
_OWN_DICTIONARIES: dict[int, str] = {}


def _own_dictionary(user: str, password: str) -> str:
    """A `user:password` dictionary file with these credentials only, mode 0600 (tempfile.mkstemp)."""
    fd, path = tempfile.mkstemp(prefix="blightscout-bus-", suffix=".dict")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(f"{user}:{password}\n")
    return path


def _remove_own_dictionary(config: zenoh.Config | None = None) -> None:
    """Remove the dictionary file written for `config` (None: every one still there)."""
    with _LOCK:
        paths = list(_OWN_DICTIONARIES.values()) if config is None else [_OWN_DICTIONARIES.get(id(config))]
        if config is None:
            _OWN_DICTIONARIES.clear()
        else:
            _OWN_DICTIONARIES.pop(id(config), None)
    for path in paths:
        if path:
            try:
                os.unlink(path)
            except OSError:
                pass


def _checked_credentials(auth: AuthConfig) -> tuple[str, str]:
    from bus.errors import BusStartError

    user, password = auth.credentials()
    if user and not password:
        raise BusStartError(f"bus: a user ({'bus.auth.user' if auth.user else ENV_USER}) but no password: set "
                            f"{ENV_PASSWORD}, bus.auth.password_file or bus.auth.password")
    if password and not user:
        raise BusStartError(f"bus: a password but no user: set {ENV_USER} or bus.auth.user")
    if ":" in user:
        raise BusStartError(f"bus: the user name {user!r} contains ':' (the dictionary separator); choose another")
    return user, password


def zenoh_config(cfg: BusConfig, role: Literal["hub", "member"] = "member") -> zenoh.Config:
    """The zenoh.Config for a session of `role`: the hub listens on cfg.hub, members connect to it.
    Raises BusStartError for credentials that cannot work (a user without a password)."""
    listen = list(cfg.listen)
    connect = list(cfg.connect)
    if role == "hub":
        listen = [cfg.hub, *[e for e in listen if e != cfg.hub]]
    elif cfg.hub and cfg.hub not in connect:
        connect.append(cfg.hub)
        listen = [e for e in listen if e != cfg.hub]
    c = zenoh.Config()

    def put(key: str, value: Any) -> None:
        c.insert_json5(key, json.dumps(value))

    put("mode", cfg.mode)
    put("scouting/multicast/enabled", False)
    put("scouting/gossip/enabled", True)
    put("listen/endpoints", listen)
    put("connect/endpoints", connect)
    lo, hi = cfg.connect_retry_ms
    put("connect/retry", {"period_init_ms": lo, "period_max_ms": hi, "period_increase_factor": 1.5})
    if role == "member" and connect:
        # a member without its hub fails at start-up within the timeout, instead of waiting in the background
        put("connect/timeout_ms", int(cfg.connect_timeout_s * 1000))
        put("connect/exit_on_failure", True)
    put("transport/shared_memory/enabled", bool(cfg.shared_memory))
    # a starved subscriber is slow, not gone: never close its link because a reliable put waited (see above)
    put("transport/link/tx/queue/congestion_control/block/wait_before_close", int(BLOCK_WAIT_BEFORE_CLOSE_S * 1e6))
    t = cfg.tls
    if t.root_ca_certificate:
        tls: dict[str, Any] = {"root_ca_certificate": t.root_ca_certificate, "enable_mtls": t.enable_mtls}
        for k in ("listen_certificate", "listen_private_key", "connect_certificate", "connect_private_key"):
            if getattr(t, k):
                tls[k] = getattr(t, k)
        put("transport/link/tls", tls)
    user, password = _checked_credentials(cfg.auth)
    own = ""
    if user and not cfg.auth.dictionary_file:
        # every session listens (the hub endpoint, or its gossip port): without a dictionary Zenoh refuses
        # every joiner, its own run's nodes included
        own = _own_dictionary(user, password)
    if user or cfg.auth.dictionary_file:
        usrpwd = {"user": user, "password": password, "dictionary_file": cfg.auth.dictionary_file or own}
        try:
            put("transport/auth/usrpwd", {k: v for k, v in usrpwd.items() if v})
        except BaseException:
            if own:
                os.unlink(own)
            raise
    if cfg.access_control:
        put("access_control", cfg.access_control)
    if own:
        with _LOCK:
            _OWN_DICTIONARIES[id(c)] = own
    return c


_OPEN: list[zenoh.Session] = []
_LOCK = threading.Lock()
#: pid of the process whose Zenoh runtime started here (a session was opened); a forked child inherits the
#: value and so knows its Zenoh is a copy whose runtime threads did not survive the fork
_ZENOH_STARTED_IN: int | None = None


def _after_fork_in_child() -> None:
    """os.fork() child: the parent's sessions (and Zenoh's runtime threads) were not copied into it. Forget them
    without closing (a close would wait on threads that do not exist here) and the parent's credential files,
    and take a fresh lock (another thread may have held it at the fork)."""
    global _LOCK
    _LOCK = threading.Lock()
    _OPEN.clear()
    _OWN_DICTIONARIES.clear()   # the parent's pending files: the parent removes them


os.register_at_fork(after_in_child=_after_fork_in_child)


def _refuse_forked_zenoh() -> None:
    from bus.errors import BusStartError

    if _ZENOH_STARTED_IN is not None and _ZENOH_STARTED_IN != os.getpid():
        raise BusStartError(f"bus: this process (pid {os.getpid()}) was forked from pid {_ZENOH_STARTED_IN}, "
                            f"which had started Zenoh; a forked Zenoh runtime hangs: start the process with "
                            f"multiprocessing.get_context('spawn') (bus.node.spawn_process does)")


def open_session(cfg: BusConfig | None = None, role: Literal["hub", "member"] = "member",
                 config: zenoh.Config | None = None) -> zenoh.Session:
    """Open (and track) a Zenoh session for `cfg` (default BusConfig()), or for a ready zenoh.Config.
    Raises BusStartError in a process forked (not spawned) from one that had opened a session."""
    global _ZENOH_STARTED_IN
    _refuse_forked_zenoh()
    heap.keep_large_blocks()     # large messages reuse heap memory instead of page-faulting in (bus/heap.py)
    z = config if config is not None else zenoh_config(cfg or BusConfig(), role)
    try:
        s = zenoh.open(z)
    finally:
        _remove_own_dictionary(z)  # read at open: the password leaves the disk at once
    with _LOCK:
        _ZENOH_STARTED_IN = os.getpid()
        _OPEN.append(s)
    return s


def open_sessions() -> list[zenoh.Session]:
    """Sessions opened through this module that are still open."""
    with _LOCK:
        _OPEN[:] = [s for s in _OPEN if not s.is_closed()]
        return list(_OPEN)


def close_all_sessions() -> int:
    """Close every tracked session still open; returns how many were open."""
    n = 0
    for s in open_sessions():
        try:
            s.close()
            n += 1
        except Exception:  # noqa: BLE001 - closing must not raise during shutdown
            pass
    return n


# Runs before threading's shutdown joins the non-daemon callback threads (atexit would be too late).
threading._register_atexit(close_all_sessions)  # type: ignore[attr-defined]
atexit.register(_remove_own_dictionary)  # configs built but never opened
