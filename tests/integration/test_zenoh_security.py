"""A Zenoh router with TLS and user/password authentication (item 5 of issue 10).

The configuration of ``docs/zenoh.md``: ``python -m gcs router --zenoh-config ROUTER.json5``
listening on ``tls/127.0.0.1:PORT`` only, with a certificate signed by a test CA made here
with ``openssl`` (skipped without it) and a dictionary of users.  Clients are Zenoh
sessions opened in this process from their own JSON5 files, through
:meth:`mavlink_dialect.zenoh.options.ZenohOptions.config` (what ``--zenoh-config`` does).
With the right password a client's publications reach another client through the router;
with a wrong password, no password, or without trusting the CA, no session opens.
"""

from __future__ import annotations

import json
import secrets
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from support import free_tcp_port, stop_process

from mavlink_dialect.zenoh.options import ZenohOptions

zenoh = pytest.importorskip("zenoh")
OPENSSL = shutil.which("openssl")
pytestmark = [pytest.mark.timeout(120),
              pytest.mark.skipif(OPENSSL is None, reason="needs openssl to make a certificate")]


def openssl(*args: str, cwd: Path) -> None:
    assert OPENSSL is not None
    subprocess.run([OPENSSL, *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_certificates(d: Path) -> None:
    """A test CA (ca.pem) and the router's key and certificate for 127.0.0.1, signed by it.

    (rustls refuses a self-signed CA certificate used as the server's own.)
    """
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    openssl("req", "-x509", *ec, "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "2",
            "-subj", "/CN=bounded-attitude test CA",
            "-addext", "basicConstraints=critical,CA:TRUE",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=d)
    openssl("req", *ec, "-keyout", "router-key.pem", "-out", "router.csr",
            "-subj", "/CN=localhost", cwd=d)
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n"
                               "basicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth\n")
    openssl("x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem",
            "-CAcreateserial", "-out", "router-cert.pem", "-days", "2", "-extfile", "ext.cnf",
            cwd=d)


def client_config(d: Path, name: str, endpoint: str, *, user: str | None,
                  password: str | None, trust_ca: bool = True) -> Path:
    """A client's JSON5 file (JSON is JSON5) as in docs/zenoh.md."""
    transport: dict[str, Any] = {}
    if trust_ca:
        transport["link"] = {"tls": {"root_ca_certificate": str(d / "ca.pem")}}
    if user is not None:
        transport["auth"] = {"usrpwd": {"user": user, "password": password}}
    cfg = {"mode": "client", "connect": {"endpoints": [endpoint]},
           "scouting": {"multicast": {"enabled": False}}, "transport": transport}
    path = d / f"{name}.json5"
    path.write_text(json.dumps(cfg, indent=2))
    return path


@pytest.fixture
def secure_router(tmp_path: Path) -> Iterator[tuple[str, dict[str, str]]]:
    """``gcs router`` with TLS and usrpwd; yields its endpoint and the users' passwords."""
    make_certificates(tmp_path)
    users = {"vehicle": secrets.token_urlsafe(12), "gcs": secrets.token_urlsafe(12)}
    (tmp_path / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in users.items()))
    (tmp_path / "users.txt").chmod(0o600)
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    router_cfg = {
        "mode": "router", "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {"tls": {"listen_certificate": str(tmp_path / "router-cert.pem"),
                             "listen_private_key": str(tmp_path / "router-key.pem")}},
            "auth": {"usrpwd": {"user": "router", "password": secrets.token_urlsafe(12),
                                "dictionary_file": str(tmp_path / "users.txt")}},
        },
    }
    (tmp_path / "router.json5").write_text(json.dumps(router_cfg, indent=2))
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs", "router", "--zenoh-config", "router.json5"],
        cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline() if proc.stdout else ""
        assert line.startswith("router: listening"), line + (proc.stdout.read()
                                                             if proc.stdout else "")
        yield endpoint, users
    finally:
        stop_process(proc)
        if proc.stdout:
            proc.stdout.close()


def open_client(path: Path) -> Any:
    return zenoh.open(ZenohOptions(config_file=path).config("client"))


def test_tls_router_with_passwords_passes_data_only_for_the_right_password(
        secure_router: tuple[str, dict[str, str]], tmp_path: Path) -> None:
    endpoint, users = secure_router
    gcs = open_client(client_config(tmp_path, "gcs", endpoint, user="gcs",
                                    password=users["gcs"]))
    vehicle = open_client(client_config(tmp_path, "vehicle", endpoint, user="vehicle",
                                        password=users["vehicle"]))
    got: list[bytes] = []
    try:
        sub = gcs.declare_subscriber("secure/**",
                                     lambda s: got.append(bytes(s.payload.to_bytes())))
        deadline = time.monotonic() + 30.0
        while b"hello" not in got:  # until the subscription has reached the router
            assert time.monotonic() < deadline, "nothing came through the router"
            vehicle.put("secure/1/telemetry", b"hello")
            time.sleep(0.1)
        refused = {
            "wrong password": client_config(tmp_path, "wrong", endpoint, user="vehicle",
                                            password=users["vehicle"] + "x"),
            "no credentials": client_config(tmp_path, "anonymous", endpoint, user=None,
                                            password=None),
            "CA not trusted": client_config(tmp_path, "untrusting", endpoint,
                                            user="vehicle", password=users["vehicle"],
                                            trust_ca=False),
            "plain TCP": client_config(tmp_path, "plain", endpoint.replace("tls/", "tcp/"),
                                       user="vehicle", password=users["vehicle"]),
        }
        for why, path in refused.items():
            session = None
            try:
                session = open_client(path)
            except zenoh.ZError:
                continue  # refused at connection: what we expect
            try:  # it opened (it should not): nothing of it may reach the subscriber
                n = len(got)
                for _ in range(20):
                    session.put("secure/1/telemetry", why.encode())
                    time.sleep(0.05)
                assert why.encode() not in got[n:], f"{why}: its data came through"
            finally:
                session.close()
            pytest.fail(f"{why}: a session opened through the secure router")
        sub.undeclare()
    finally:
        vehicle.close()
        gcs.close()
