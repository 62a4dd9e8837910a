"""``zentrack site init DIR --scenario S [--set k=v …]``: the credentials the hosts' routers of a
secure run across machines authenticate each other with (docs/deployment.md, docs/security.md).

Made once for a set of machines and copied to each of them (scp); ``zentrack launch S --secure
--host NAME --site DIR`` reads it.  DIR (mode 0700, every file 0600) holds:

- ``ca.pem`` / ``ca.key``: a private certificate authority (the key is only needed to add a
  host later; keep it off the robots if you like);
- ``hosts/<name>.pem`` / ``hosts/<name>.key``: each host's router certificate, signed by the
  CA, for the addresses of its ``listen`` endpoints (IP or DNS subject alternative names), used
  both to listen and to dial (mutual TLS);
- ``router.secret``: ``user:password`` the routers also present to each other (usrpwd), so a
  router accepts another only with a certificate of this CA *and* this password.

The certificates are made with the ``openssl`` command-line tool (present on every Linux
distribution; no Python dependency for a one-time step).  The per-run credentials of each
host's components are still made fresh by each launcher and deleted after the run.
"""

from __future__ import annotations

import ipaddress
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from zentrack.components.security import (
    Credential,
    PeerRouters,
    TlsFiles,
    new_password,
    write_private,
)
from zentrack.config.scenario import (
    Scenario,
    ScenarioError,
    add_set_flag,
    load_scenario,
    router_connect,
)
from zentrack.options import Parser, examples, fail

SITE_DOC = """\
Credentials for a secure run across machines: the certificates and the
secret the hosts' routers authenticate each other with (mutual TLS and a
password).  Made once with "site init", copied to each machine, read by
"zentrack launch S --secure --host NAME --site DIR".  The per-run credentials
of each host's components are still made fresh by each launch.
Details: docs/deployment.md, docs/security.md."""

ROUTER_USER = "zentrack-router"
DAYS = 825


class SiteError(ValueError):
    """A site folder that cannot be used; the message says what is missing."""


def _openssl(*args: str, cwd: Path) -> None:
    try:
        subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)
    except FileNotFoundError:
        raise SiteError("zentrack site init needs the openssl command-line tool") from None
    except subprocess.CalledProcessError as e:
        raise SiteError(f"openssl {args[0]} failed: {e.stderr.decode(errors='replace')}") from None


def _names(sc: Scenario, host: str) -> list[str]:
    """subjectAltName entries for a host: the addresses of its listen endpoints."""
    out = []
    for ep in sc.hosts[host].listen:
        addr = ep.partition("/")[2].rsplit(":", 1)[0].strip("[]")
        try:
            ipaddress.ip_address(addr)
            out.append(f"IP:{addr}")
        except ValueError:
            out.append(f"DNS:{addr}")
    return out or [f"DNS:{host}"]


def init_site(directory: Path, sc: Scenario) -> Path:
    if not sc.hosts:
        raise SiteError("the scenario has no [hosts]: a site is for a run across machines")
    d = Path(directory)
    (d / "hosts").mkdir(parents=True, exist_ok=True)
    d.chmod(0o700)
    (d / "hosts").chmod(0o700)
    _openssl("genrsa", "-out", "ca.key", "2048", cwd=d)
    _openssl(
        "req", "-x509", "-new", "-key", "ca.key", "-sha256", "-days", str(DAYS),
        "-subj", "/CN=zentrack site CA", "-out", "ca.pem", cwd=d,
    )  # fmt: skip
    for host in sc.hosts:
        ext = d / "hosts" / f"{host}.ext"
        ext.write_text(
            "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\n"
            "extendedKeyUsage=serverAuth,clientAuth\n"
            f"subjectAltName={','.join(_names(sc, host))}\n"
        )
        _openssl("genrsa", "-out", f"hosts/{host}.key", "2048", cwd=d)
        _openssl(
            "req", "-new", "-key", f"hosts/{host}.key", "-subj", f"/CN={common_name(host)}",
            "-out", f"hosts/{host}.csr", cwd=d,
        )  # fmt: skip
        _openssl(
            "x509", "-req", "-in", f"hosts/{host}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
            "-CAcreateserial", "-days", str(DAYS), "-sha256", "-extfile", f"hosts/{host}.ext",
            "-out", f"hosts/{host}.pem", cwd=d,
        )  # fmt: skip
        for leftover in (ext, d / "hosts" / f"{host}.csr"):
            leftover.unlink()
    write_private(d / "router.secret", f"{ROUTER_USER}:{new_password()}\n")
    for f in [*d.glob("*"), *(d / "hosts").glob("*")]:
        if f.is_file():
            f.chmod(0o600)
    return d


@dataclass(frozen=True)
class Site:
    tls: TlsFiles
    peer: PeerRouters


def load_site(directory: Path | str, sc: Scenario, host: str) -> Site:
    """This host's router certificate and the routers' shared credential."""
    d = Path(directory)
    cert, key = d / "hosts" / f"{host}.pem", d / "hosts" / f"{host}.key"
    for f in (d / "ca.pem", cert, key, d / "router.secret"):
        if not f.is_file():
            raise SiteError(f"--site {d}: no {f.relative_to(d)} (made by zentrack site init)")
    user, _, password = (d / "router.secret").read_text().strip().partition(":")
    if not user or not password:
        raise SiteError(f"--site {d}: router.secret is not user:password")
    tls = TlsFiles(
        root_ca_certificate=d / "ca.pem",
        listen_certificate=cert,
        listen_private_key=key,
        enable_mtls=True,
        connect_certificate=cert,
        connect_private_key=key,
    )
    others = tuple(common_name(h) for h in sc.hosts if h != host)
    return Site(tls, PeerRouters(Credential(user, password), router_connect(sc, host), others))


def common_name(host: str) -> str:
    """The subject common name of a host's router certificate (its ACL subject elsewhere)."""
    return f"zentrack-router-{host}"


def check_secure_hosts(sc: Scenario) -> None:
    """A secure run across hosts links its routers over TLS only."""
    for name, h in sc.hosts.items():
        for fld, eps in (("listen", h.listen), ("connect", router_connect(sc, name))):
            for i, ep in enumerate(eps):
                if not ep.startswith("tls/"):
                    raise ScenarioError(
                        f"hosts.{name}.{fld}[{i}]: a secure run across hosts links its routers "
                        f"with tls/… endpoints (mutual TLS), got {ep!r}"
                    )


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog="zentrack site",
        description=SITE_DOC,
        epilog=examples(
            "zentrack site init site/ --scenario lab.toml   # its [hosts] listen on tls/...",
            "zentrack launch lab.toml --host robot --secure --site site/",
        ),
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    init = sub.add_parser(
        "init",
        help="make the CA, each host's router certificate, the secret",
        description="Make a site folder for a scenario's [hosts]: a CA, each host's router\n"
        "certificate and the routers' secret.  Copy it to each machine (it is secret).",
        epilog=examples(
            "zentrack site init site/ --scenario lab.toml   # its [hosts] listen on tls/...",
        ),
    )
    init.add_argument("directory", type=Path)
    init.add_argument("--scenario", required=True, help="the scenario whose [hosts] to cover")
    add_set_flag(init, "a scenario field", "'hosts.ws.listen=[\"tls/10.0.0.2:7447\"]'")
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario, args.overrides)
        check_secure_hosts(sc)
        d = init_site(args.directory, sc)
    except (ScenarioError, SiteError) as e:
        fail("zentrack site", str(e))
    print(f"site for hosts {sorted(sc.hosts)} in {d}: copy it to each machine (it is secret)")
    return 0


__all__ = [
    "ROUTER_USER",
    "Site",
    "SiteError",
    "check_secure_hosts",
    "init_site",
    "load_site",
    "main",
]


if __name__ == "__main__":
    sys.exit(main())
