"""Building blocks of ``zentrack launch --secure``: per-run Zenoh credentials and a default-deny ACL.

A :class:`SecurityPlan` is made once per run from the scenario's robots and controllers.  It
generates one random password per *identity* (the robot process of each robot, each
controller process, each trajectory generator, the logger, the operator/launcher), and writes,
into a private folder of the run (mode 0700, every file 0600):

- ``users.txt``: the router's user/password dictionary (``transport/auth/usrpwd/dictionary_file``);
- ``router.json5``: the run router's config: listen endpoint(s), usrpwd with that dictionary and
  an ``access_control`` block with ``default_permission: "deny"``;
- ``clients/<user>.json5``: one client config per identity: ``mode: "client"``, the connect
  endpoint(s), that identity's user and password (and, with TLS, the CA, embedded).

Components read their file with ``--zenoh-config`` (:meth:`SecurityPlan.component_args`); no
password ever appears on a command line, in the environment, in a log or in a ``repr``.

What the ACL allows (zenoh 1.x ``access_control``; rules are enforced by the router on each
client's transport, ``ingress`` = what a client sends, ``egress`` = what the router forwards to
it; everything not allowed is dropped):

- ``robot.<r>``: puts ``<p>/<r>/pose``, ``applied``, ``event``; tokens
  ``<p>/<r>/alive/{sim,bridge,robot}/*``;
- ``controller.<r>.<c>``: puts ``<p>/<r>/cmd/<c>``, ``<p>/<r>/state/<c>``, ``<p>/<r>/event``;
  token ``<p>/<r>/alive/controller/<c>``;
- ``trajectory.<r>``: puts ``<p>/<r>/reference``, ``<p>/<r>/event``; tokens
  ``<p>/<r>/alive/trajectory/*``;
- ``operator`` (the launcher): puts ``<p>/<r>/select`` and ``<p>/<r>/event`` of every robot; tokens
  ``<p>/@run/alive/{launcher,operator}/*``;
- ``logger``: puts nothing; tokens ``<p>/@run/alive/logger/*``.

Every identity may declare subscribers, liveliness subscribers and liveliness queries on
``<p>/**`` and ``<p>/@run/**`` and receive the puts and tokens they match (reads are open to
authenticated users; integrity, not secrecy, is what the ACL protects).  ``<p>/<r>/event`` is
shared by the robot's own identities (controllers and the trajectory put their ``done`` markers
there; the logger's drain relies on them), so the ``Event.source`` field is not authenticated.  Queries, queryables,
replies and deletes are denied to everyone.

The builders return dicts (only :meth:`TlsFiles.client_section` reads a file: the CA);
:meth:`SecurityPlan.for_scenario` writes the files.  There is no module-level state.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import secrets
import shutil
import stat
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from zentrack.messages.wire import (
    RUN_CHUNK,
    TOPIC_ALIVE,
    Keys,
    all_keys,
    check_name,
    check_prefix,
)

__all__ = [
    "ALIVE_COMPONENTS",
    "ROLES",
    "Credential",
    "Identity",
    "PeerRouters",
    "SecurityPlan",
    "TlsFiles",
    "acl_config",
    "client_config",
    "new_password",
    "publish_keys",
    "read_keys",
    "router_config",
    "scrub_env",
    "token_keys",
    "write_private",
]

#: identities tied to one robot
ROBOT_ROLES = ("robot", "controller", "trajectory")
#: identities of the run (one each)
RUN_ROLES = ("operator", "logger")
ROLES = ROBOT_ROLES + RUN_ROLES

#: the ``<component>`` chunks of liveliness keys each role may declare tokens on
#: (``<p>/<r>/alive/<component>/<name>``; run roles: ``<p>/@run/alive/<component>/<name>``)
ALIVE_COMPONENTS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "robot": ("sim", "bridge", "robot"),
        "controller": ("controller",),
        "trajectory": ("trajectory",),
        "operator": ("launcher", "operator"),
        "logger": ("logger",),
    }
)

#: Zenoh ACL message kinds (zenoh 1.x ``AclMessage``)
READ_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
RECEIVE_MESSAGES = ("put", "liveliness_token")

PASSWORD_BYTES = 24
DIR_MODE = 0o700
FILE_MODE = 0o600


# ---------------------------------------------------------------------------------------------
# identities and credentials
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, order=True)
class Identity:
    """One process identity: ``role`` plus, for robot roles, ``robot`` (and ``name`` for a
    controller).  Its Zenoh user name is :attr:`user` (``.`` separates the parts: names never
    contain a ``.``, and a ``:`` would break the dictionary file)."""

    role: str
    robot: str | None = None
    name: str | None = None

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"unknown role {self.role!r}: one of {', '.join(ROLES)}")
        if self.role in RUN_ROLES:
            if self.robot is not None or self.name is not None:
                raise ValueError(f"role {self.role!r} is run-level: no robot or name")
            return
        if self.robot is None:
            raise ValueError(f"role {self.role!r} needs a robot")
        check_name(self.robot, "robot name")
        if self.role == "controller":
            if self.name is None:
                raise ValueError("role 'controller' needs a controller name")
            check_name(self.name, "controller name")
        elif self.name is not None:
            raise ValueError(f"role {self.role!r} takes no name (one per robot)")

    @property
    def user(self) -> str:
        parts = [self.role, self.robot, self.name]
        return ".".join(p for p in parts if p is not None)


class Credential:
    """A user name and its password.  ``repr``/``str`` never show the password."""

    __slots__ = ("_password", "user")

    def __init__(self, user: str, password: str) -> None:
        if not user or ":" in user or any(c.isspace() for c in user):
            raise ValueError("user names may not be empty or contain ':' or whitespace")
        if not password or any(c.isspace() for c in password):
            raise ValueError("passwords may not be empty or contain whitespace")
        self.user = user
        self._password = password

    @property
    def password(self) -> str:
        return self._password

    def __repr__(self) -> str:
        return f"Credential(user={self.user!r}, password='***')"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Credential):
            return NotImplemented
        return self.user == other.user and secrets.compare_digest(self._password, other._password)

    def __hash__(self) -> int:
        return hash(self.user)

    def __reduce__(self) -> Any:  # no pickling: it would carry the password out of the run
        raise TypeError("Credential objects are not picklable")


def new_password(nbytes: int = PASSWORD_BYTES) -> str:
    """A random password from :mod:`secrets` (URL-safe base64: no ':' and no whitespace)."""
    return secrets.token_urlsafe(nbytes)


@dataclass(frozen=True)
class TlsFiles:
    """PEM files for ``tls/…`` endpoints (``transport/link/tls``).

    The router needs all three; clients only need the CA that signed the router's certificate
    (embedded in their config, see :meth:`client_section`).  With ``enable_mtls`` the router also asks clients for a
    certificate signed by that CA (then give each client host ``connect_certificate`` /
    ``connect_private_key`` in its own config; not generated here)."""

    root_ca_certificate: Path
    listen_certificate: Path | None = None
    listen_private_key: Path | None = None
    enable_mtls: bool = False
    #: what a router presents when it dials another one (mutual TLS between hosts' routers)
    connect_certificate: Path | None = None
    connect_private_key: Path | None = None

    def router_section(self) -> dict[str, Any]:
        if self.listen_certificate is None or self.listen_private_key is None:
            raise ValueError("a TLS router needs listen_certificate and listen_private_key")
        out: dict[str, Any] = {
            "root_ca_certificate": str(self.root_ca_certificate),
            "listen_certificate": str(self.listen_certificate),
            "listen_private_key": str(self.listen_private_key),
        }
        if self.enable_mtls:
            out["enable_mtls"] = True
        if self.connect_certificate is not None and self.connect_private_key is not None:
            out["connect_certificate"] = str(self.connect_certificate)
            out["connect_private_key"] = str(self.connect_private_key)
        return out

    def client_section(self) -> dict[str, Any]:
        """Clients get the CA itself (``root_ca_certificate_base64``: base64 of the PEM), so a
        client config file is self-contained and can be copied to another host as is."""
        pem = Path(self.root_ca_certificate).read_bytes()
        return {"root_ca_certificate_base64": base64.b64encode(pem).decode("ascii")}


@dataclass(frozen=True)
class PeerRouters:
    """A run across hosts (docs/deployment.md): how this host's router and the other hosts' routers
    authenticate each other.  Every router holds a certificate of the site's CA and asks the
    other for one (mutual TLS on the ``tls/…`` endpoints between hosts), and they share one
    router user (usrpwd: in each router's dictionary, and what a router presents when it
    dials).  ``connect``: the other routers this one dials."""

    credential: Credential
    connect: tuple[str, ...] = ()
    #: the other routers' certificate common names: their ACL subject (a router that dials
    #: presents the password, so only the listening side could match it by user name)
    common_names: tuple[str, ...] = ()


# ---------------------------------------------------------------------------------------------
# key expressions per role (built from the wire contract, never hand-written)
# ---------------------------------------------------------------------------------------------


def _run_base(prefix: str) -> str:
    return f"{check_prefix(prefix)}/{RUN_CHUNK}"


def read_keys(prefix: str) -> list[str]:
    """What every authenticated identity may subscribe to.  ``@run`` is a verbatim chunk in
    Zenoh 1.x (``**`` never matches it), so it is listed on its own."""
    return [all_keys(prefix), f"{_run_base(prefix)}/**"]


def publish_keys(prefix: str, ident: Identity, robots: Iterable[str] = ()) -> list[str]:
    """The keys ``ident`` may put on (``robots``: every robot of the run, for the operator)."""
    if ident.role == "robot":
        k = Keys(ident.robot or "", prefix)
        return [k.pose, k.applied, k.event]
    if ident.role == "controller":
        k = Keys(ident.robot or "", prefix)
        return [k.cmd(ident.name or ""), k.state(ident.name or ""), k.event]
    if ident.role == "trajectory":
        k = Keys(ident.robot or "", prefix)
        return [k.reference, k.event]
    if ident.role == "operator":  # select, and the launcher's Events (a component failed)
        return [k for r in robots for k in (Keys(r, prefix).select, Keys(r, prefix).event)]
    return []  # logger: read-only


def token_keys(prefix: str, ident: Identity) -> list[str]:
    """The liveliness keys ``ident`` may declare tokens on."""
    comps = ALIVE_COMPONENTS[ident.role]
    if ident.role in RUN_ROLES:
        return [f"{_run_base(prefix)}/{TOPIC_ALIVE}/{c}/*" for c in comps]
    k = Keys(ident.robot or "", prefix)
    if ident.role == "controller":
        return [k.alive_controller(ident.name or "")]
    return [f"{k.base}/{TOPIC_ALIVE}/{c}/*" for c in comps]


# ---------------------------------------------------------------------------------------------
# config builders (pure)
# ---------------------------------------------------------------------------------------------


def _rule(rid: str, messages: Sequence[str], flows: Sequence[str], keys: Sequence[str]) -> dict:
    return {
        "id": rid,
        "permission": "allow",
        "messages": list(messages),
        "flows": list(flows),
        "key_exprs": list(keys),
    }


def acl_config(
    prefix: str,
    identities: Sequence[Identity],
    robots: Sequence[str],
    peer_names: Sequence[str] = (),
) -> dict:
    """The router's ``access_control`` block: default deny, one subject per user name.

    ``peer_names``: the certificate common names of the other hosts' routers (a run across
    hosts) — they forward what their own clients were allowed to put (their ACL checked it), so
    they may subscribe, put and declare tokens on every key of the run."""
    if not identities:
        raise ValueError("no identities")
    reads = read_keys(prefix)
    users = [i.user for i in identities]
    rules = [
        _rule("read", READ_MESSAGES, ("ingress", "egress"), reads),
        _rule("receive", RECEIVE_MESSAGES, ("egress",), reads),
    ]
    subjects: list[dict[str, Any]] = [{"id": "authenticated", "usernames": users}]
    policies: list[dict[str, Any]] = [
        {"id": "authenticated-read", "rules": ["read", "receive"], "subjects": ["authenticated"]}
    ]
    if peer_names:
        rules.append(_rule("peer-router", RECEIVE_MESSAGES, ("ingress",), reads))
        subjects.append({"id": "peer-router", "cert_common_names": list(peer_names)})
        policies.append(
            {
                "id": "peer-router",
                "rules": ["read", "receive", "peer-router"],
                "subjects": ["peer-router"],
            }
        )
    for ident in identities:
        own: list[str] = []
        pub = publish_keys(prefix, ident, robots)
        if pub:
            rules.append(_rule(f"put:{ident.user}", ("put",), ("ingress",), pub))
            own.append(f"put:{ident.user}")
        rules.append(
            _rule(
                f"token:{ident.user}",
                ("liveliness_token",),
                ("ingress",),
                token_keys(prefix, ident),
            )
        )
        own.append(f"token:{ident.user}")
        subjects.append({"id": f"user:{ident.user}", "usernames": [ident.user]})
        policies.append(
            {"id": f"own:{ident.user}", "rules": own, "subjects": [f"user:{ident.user}"]}
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def router_config(
    listen: Sequence[str],
    dictionary_file: Path | str,
    acl: Mapping[str, Any],
    tls: TlsFiles | None = None,
    peer: PeerRouters | None = None,
) -> dict[str, Any]:
    """The run router's Zenoh config.  It holds no client password (those are in the
    dictionary file); with ``peer`` (a run across hosts) it holds the routers' shared one,
    which it presents when it dials another host's router."""
    usrpwd: dict[str, Any] = {"dictionary_file": str(dictionary_file)}
    if peer is not None:
        usrpwd |= {"user": peer.credential.user, "password": peer.credential.password}
    transport: dict[str, Any] = {"auth": {"usrpwd": usrpwd}}
    if tls is not None:
        transport["link"] = {"tls": tls.router_section()}
    out: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": transport,
        "access_control": dict(acl),
    }
    if peer is not None and peer.connect:
        out["connect"] = {"endpoints": list(peer.connect)}
    return out


def client_config(
    connect: Sequence[str], cred: Credential, tls: TlsFiles | None = None
) -> dict[str, Any]:
    """A component's Zenoh config: client of the run router, with its own credentials.
    Client mode matters: a peer would listen and accept unauthenticated direct links."""
    transport: dict[str, Any] = {"auth": {"usrpwd": {"user": cred.user, "password": cred.password}}}
    if tls is not None:
        transport["link"] = {"tls": tls.client_section()}
    return {
        "mode": "client",
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": transport,
    }


def dictionary_text(creds: Iterable[Credential]) -> str:
    return "".join(f"{c.user}:{c.password}\n" for c in creds)


# ---------------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------------


def write_private(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` with mode 0600 (created so; never follows a symlink)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(path, flags, FILE_MODE)
    try:
        os.fchmod(fd, FILE_MODE)  # an existing file keeps its mode on O_CREAT: force it
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            fd = -1
            f.write(text)
    finally:
        if fd >= 0:
            os.close(fd)
    return path


def _private_dir(path: Path) -> Path:
    path.mkdir(mode=DIR_MODE, parents=True, exist_ok=True)
    st = path.lstat()
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise ValueError(f"{path} is not a directory")
    if st.st_uid != os.getuid():
        raise PermissionError(f"{path} is not owned by this user")
    os.chmod(path, DIR_MODE)
    return path


def scrub_env(env: Mapping[str, str]) -> dict[str, str]:
    """A copy of ``env`` for a secure component's process, without the variables that would
    make Zenoh log its configuration (``RUST_LOG``: at debug level Zenoh prints the whole
    config, password included) or load another one (``ZENOH_*``)."""
    return {k: v for k, v in env.items() if k != "RUST_LOG" and not k.startswith("ZENOH_")}


# ---------------------------------------------------------------------------------------------
# the plan
# ---------------------------------------------------------------------------------------------


def _identities(robots: Mapping[str, Sequence[str]]) -> list[Identity]:
    out: list[Identity] = []
    for robot, controllers in robots.items():
        out.append(Identity("robot", robot))
        out.append(Identity("trajectory", robot))
        names = list(controllers)
        if len(set(names)) != len(names):
            raise ValueError(f"robot {robot!r}: duplicate controller names")
        out.extend(Identity("controller", robot, c) for c in names)
    out.append(Identity("operator"))
    out.append(Identity("logger"))
    return out


def _as_list(endpoints: str | Sequence[str]) -> list[str]:
    out = [endpoints] if isinstance(endpoints, str) else list(endpoints)
    if not out:
        raise ValueError("at least one endpoint is needed")
    return out


@dataclass(frozen=True, repr=False)
class SecurityPlan:
    """Credentials and config files of one secure run.  Make it with :meth:`for_scenario`."""

    prefix: str
    robots: Mapping[str, tuple[str, ...]]
    connect: tuple[str, ...]
    listen: tuple[str, ...]
    directory: Path
    tls: TlsFiles | None = None
    #: a run across hosts: the other hosts' routers (docs/deployment.md)
    peer: PeerRouters | None = field(default=None, compare=False)
    _creds: Mapping[Identity, Credential] = field(default_factory=dict, compare=False)

    @classmethod
    def for_scenario(
        cls,
        prefix: str,
        robots: Mapping[str, Sequence[str]],
        endpoint: str | Sequence[str],
        run_dir: Path | str | None = None,
        *,
        listen: str | Sequence[str] | None = None,
        tls: TlsFiles | None = None,
        peer: PeerRouters | None = None,
    ) -> SecurityPlan:
        """Generate credentials for every process of a run and write the config files.

        ``robots``: robot name → names of *all* controllers that may run for it (the ACL is
        fixed when the router starts: a controller started mid-run for hot swap must be listed
        here).  ``endpoint``: what clients connect to (e.g. ``tcp/127.0.0.1:7447`` or
        ``tls/host:7447``); ``listen``: what the router listens on (default: ``endpoint``).
        Files go to ``<run_dir>/security/`` (a fresh private temporary folder if ``run_dir``
        is None).  ``peer``: a run across hosts — the routers' shared credential and whom this
        host's router dials; ``tls`` then holds this host's router certificate (its clients
        reach it on a plain loopback endpoint, so their configs carry no TLS).
        """
        check_prefix(prefix)
        if not robots:
            raise ValueError("a secure run needs at least one robot")
        robots_t = {check_name(r, "robot name"): tuple(cs) for r, cs in robots.items()}
        idents = _identities(robots_t)
        creds = {i: Credential(i.user, new_password()) for i in idents}
        if run_dir is None:
            directory = Path(tempfile.mkdtemp(prefix="zentrack-secure-"))
        else:
            directory = Path(run_dir) / "security"
        connect = _as_list(endpoint)
        plan = cls(
            prefix=prefix,
            robots=MappingProxyType(robots_t),
            connect=tuple(connect),
            listen=tuple(_as_list(listen) if listen is not None else connect),
            directory=directory,
            tls=tls,
            peer=peer,
            _creds=MappingProxyType(creds),
        )
        plan.write()
        return plan

    # -- identities --------------------------------------------------------------------------

    @property
    def identities(self) -> list[Identity]:
        return list(self._creds)

    @property
    def users(self) -> list[str]:
        return [i.user for i in self._creds]

    def identity(self, role: str, robot: str | None = None, name: str | None = None) -> Identity:
        ident = Identity(role, robot, name)
        if ident not in self._creds:
            raise KeyError(f"no identity {ident.user!r} in this plan")
        return ident

    def credential(
        self, role: str, robot: str | None = None, name: str | None = None
    ) -> Credential:
        """The credential of one identity (for tests and hand-made configs: keep it secret)."""
        return self._creds[self.identity(role, robot, name)]

    # -- configs -----------------------------------------------------------------------------

    @property
    def dictionary_path(self) -> Path:
        return self.directory / "users.txt"

    @property
    def router_config_path(self) -> Path:
        return self.directory / "router.json5"

    def client_config_path(
        self, role: str, robot: str | None = None, name: str | None = None
    ) -> Path:
        """The client config file of one identity, e.g. ``("controller", "r1", "mit")``,
        ``("robot", "r1")``, ``("trajectory", "r1")``, ``("operator",)``, ``("logger",)``."""
        ident = self.identity(role, robot, name)
        return self.directory / "clients" / f"{ident.user}.json5"

    def acl(self) -> dict[str, Any]:
        peers = self.peer.common_names if self.peer is not None else ()
        return acl_config(self.prefix, self.identities, list(self.robots), peers)

    def router_config(self) -> dict[str, Any]:
        return router_config(self.listen, self.dictionary_path, self.acl(), self.tls, self.peer)

    @property
    def _client_tls(self) -> TlsFiles | None:
        """Across hosts the clients reach their router on loopback: no TLS for them."""
        return self.tls if self.peer is None else None

    def client_config(
        self, role: str, robot: str | None = None, name: str | None = None
    ) -> dict[str, Any]:
        """The client config dict of one identity (contains its password)."""
        return client_config(self.connect, self.credential(role, robot, name), self._client_tls)

    def component_args(
        self, role: str, robot: str | None = None, name: str | None = None
    ) -> list[str]:
        """Command-line flags for a component (no secret in them: only a file path)."""
        args = [
            "--zenoh-config",
            str(self.client_config_path(role, robot, name)),
            "--mode",
            "client",
        ]
        for ep in self.connect:
            args += ["--connect", ep]
        return args

    def router_args(self) -> list[str]:
        """Flags for ``zentrack router`` (its ``--listen`` flags override the file's)."""
        args = ["--zenoh-config", str(self.router_config_path)]
        for ep in self.listen:
            args += ["--listen", ep]
        return args

    def write(self) -> None:
        """(Re)write every file of the plan: directory 0700, files 0600."""
        _private_dir(self.directory)
        clients = _private_dir(self.directory / "clients")
        creds = list(self._creds.values()) + ([self.peer.credential] if self.peer else [])
        write_private(self.dictionary_path, dictionary_text(creds))
        write_private(self.router_config_path, json.dumps(self.router_config(), indent=2) + "\n")
        for ident, cred in self._creds.items():
            text = json.dumps(client_config(self.connect, cred, self._client_tls), indent=2) + "\n"
            write_private(clients / f"{ident.user}.json5", text)

    def remove(self) -> None:
        """Delete the plan's folder (credentials are per run: nothing to keep)."""
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(self.directory)

    def describe(self) -> list[str]:
        """Human-readable lines: who may put what (safe to log: no password)."""
        lines = [f"secure run: {len(self._creds)} users, default deny, router {self.listen}"]
        robots = list(self.robots)
        for ident in self._creds:
            pub = ", ".join(publish_keys(self.prefix, ident, robots)) or "-"
            lines.append(f"  {ident.user}: put {pub}")
        return lines

    def __repr__(self) -> str:
        robots = {r: list(cs) for r, cs in self.robots.items()}
        return (
            f"SecurityPlan(prefix={self.prefix!r}, robots={robots!r}, "
            f"connect={list(self.connect)!r}, users={len(self._creds)}, "
            f"directory={str(self.directory)!r}, tls={self.tls is not None})"
        )

    __str__ = __repr__

    def __reduce__(self) -> Any:
        raise TypeError("SecurityPlan objects are not picklable (they hold passwords)")
