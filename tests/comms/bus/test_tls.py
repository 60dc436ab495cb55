"""TLS files for a run: made owner-only, checked before any connection (one line naming the file, exit
2), merged into a user's Zenoh configuration, and clear text off this machine refused."""

import argparse
import datetime as dt
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from comms.bus import tls
from comms.bus.acl import Credentials
from comms.bus.private import private_write
from comms.bus.session import add_connection_flags, checked, session_config
from world.config import ConfigError


def mrta(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "comms.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    files = tls.make_run_pki(d / "run", "r1", ["hub1", "hub2"], {"router": ["localhost", "127.0.0.1"]})
    other = tls.make_run_pki(d / "other", "r2", ["hub1"], {"router": ["localhost"]})
    old = tls.make_run_pki(d / "old", "r3", ["hub1"], {"router": ["localhost"]},
                           now=dt.datetime.now(dt.timezone.utc) - dt.timedelta(days=40), valid_days=30)
    Credentials({"hub1": "pw1"}).write(d / "run")
    return {"dir": d, "run": files, "other": other, "old": old}


def test_keys_are_owner_only_and_certificates_name_their_role(pki):
    files = pki["run"]
    for name, f in files.items():
        assert stat.S_IMODE(f.key.stat().st_mode) == 0o600
        cert = tls.check_identity(f.ca, f.cert, f.key, role=name)
        assert tls.common_name(cert) == name
    assert stat.S_IMODE(files["hub1"].ca.parent.stat().st_mode) == 0o700
    assert not list(files["hub1"].ca.parent.glob("ca.key"))  # the CA's key is not kept


def test_a_secret_replaces_whatever_was_there_without_writing_through_it(tmp_path):
    wide = tmp_path / "a.key"
    wide.write_text("old")
    os.chmod(wide, 0o644)
    target = tmp_path / "elsewhere"
    target.write_text("untouched")
    link = tmp_path / "b.key"
    link.symlink_to(target)
    for path in (wide, link):
        private_write(path, "secret")
        assert not path.is_symlink() and path.read_text() == "secret"
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert target.read_text() == "untouched"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def _hub_args(files: tls.TlsFiles, creds: Path, **swap) -> list[str]:
    paths = {"ca": files.ca, "cert": files.cert, "key": files.key, **swap}
    return ["hub", "--hub", "1", "--run", "r1", "--connect", "tls/127.0.0.1:9", "--credentials", str(creds),
            "--tls-ca", str(paths["ca"]), "--tls-cert", str(paths["cert"]), "--tls-key", str(paths["key"])]


def test_bad_tls_files_are_one_line_naming_the_file_and_exit_2(pki, tmp_path):
    run, other, old = pki["run"], pki["other"], pki["old"]
    creds = pki["dir"] / "run" / "hub1.credentials"
    shared_key = tmp_path / "hub1.key"
    shared_key.write_bytes(run["hub1"].key.read_bytes())
    os.chmod(shared_key, 0o640)
    cases = [
        ({"cert": tmp_path / "missing.pem"}, "missing.pem", "does not exist"),
        ({"cert": old["hub1"].cert, "ca": old["hub1"].ca}, str(old["hub1"].ca), "expired"),
        ({"cert": other["hub1"].cert}, str(other["hub1"].cert), "not signed by the CA"),
        ({"ca": other["hub1"].ca}, str(run["hub1"].cert), "not signed by the CA"),
        ({"cert": run["hub2"].cert, "key": run["hub2"].key}, str(run["hub2"].cert), "issued to 'hub2'"),
        ({"key": run["hub2"].key}, str(run["hub2"].key), "does not belong"),
        ({"key": shared_key}, str(shared_key), "group or others (mode 0640)"),
        ({"cert": creds}, str(creds), "not a PEM certificate"),
    ]
    for swap, names, problem in cases:
        out = mrta(*_hub_args(run["hub1"], creds, **swap))
        assert out.returncode == 2, (swap, out.stderr)
        assert out.stdout == "" and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert names in out.stderr and problem in out.stderr, out.stderr


def test_an_expired_certificate_alone_is_named(pki):
    old = pki["old"]["hub1"]
    with pytest.raises(tls.TlsError, match="expired on"):
        tls.check_identity(pki["run"]["hub1"].ca, old.cert, old.key)


@pytest.mark.parametrize("role,endpoint", [
    (["router", "--listen"], "tcp/0.0.0.0:0"),
    (["router", "--listen"], "tcp/10.213.9.9:7447"),
    (["hub", "--hub", "1", "--run", "r", "--connect"], "tcp/10.213.9.9:7447"),
    (["world", "--run", "r", "--connect", "tcp/127.0.0.1:9", "--listen"], "tcp/[::]:0"),
])
def test_clear_text_off_this_machine_is_refused_before_listening(role, endpoint):
    out = mrta(*role, endpoint)
    assert out.returncode == 2 and out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and endpoint in out.stderr and "--insecure" in out.stderr


def test_insecure_allows_it_and_loopback_or_tls_needs_no_leave():
    parser = argparse.ArgumentParser()
    add_connection_flags(parser)
    for argv, ok in [(["--connect", "tcp/10.213.9.9:7447"], False),
                     (["--connect", "tcp/10.213.9.9:7447", "--insecure"], True),
                     (["--connect", "tcp/localhost:7447", "--listen", "tcp/127.0.0.1:0"], True),
                     (["--connect", "tls/10.213.9.9:7447"], True)]:
        args = parser.parse_args([*argv, "--run", "r"])
        if ok:
            session_config(args)
        else:
            with pytest.raises(ConfigError, match="not TLS"):
                session_config(args)


def test_credentials_and_tls_merge_into_the_users_config(pki, tmp_path):
    """The user's file sets TLS and other transport settings; --credentials must add to them, and the
    flags' TLS settings must leave the rest of the user's transport section alone."""
    run = pki["run"]["hub1"]
    user = tmp_path / "user.json5"
    user.write_text(json.dumps({
        "mode": "client",
        "connect": {"endpoints": ["tls/localhost:7447"]},
        "transport": {"link": {"tls": {"root_ca_certificate": str(run.ca), "enable_mtls": True,
                                       "connect_certificate": str(run.cert),
                                       "connect_private_key": str(run.key)}},
                      "unicast": {"lowlatency": False, "max_links": 3}},
        "timestamping": {"enabled": {"client": True}},
    }))
    parser = argparse.ArgumentParser()
    add_connection_flags(parser)
    creds = pki["dir"] / "run" / "hub1.credentials"
    conf = session_config(parser.parse_args(["--zenoh-config", str(user), "--credentials", str(creds), "--run", "r"]))
    got = json.loads(conf.get_json("transport"))
    assert got["link"]["tls"]["root_ca_certificate"] == str(run.ca)
    assert got["link"]["tls"]["connect_certificate"] == str(run.cert) and got["link"]["tls"]["enable_mtls"]
    assert got["auth"]["usrpwd"]["user"] == "hub1" and got["auth"]["usrpwd"]["password"] == "pw1"
    assert got["unicast"]["max_links"] == 3
    assert json.loads(conf.get_json("connect/endpoints")) == ["tls/localhost:7447"]
    assert json.loads(conf.get_json("timestamping/enabled")) == {"client": True}

    conf = session_config(parser.parse_args(
        ["--zenoh-config", str(user), "--credentials", str(creds), "--run", "r", "--connect", "tls/127.0.0.1:1",
         "--tls-ca", str(run.ca), "--tls-cert", str(run.cert), "--tls-key", str(run.key)]))
    got = json.loads(conf.get_json("transport"))
    assert got["unicast"]["max_links"] == 3 and got["link"]["tls"]["verify_name_on_connect"]
    assert json.loads(conf.get_json("connect/endpoints")) == ["tls/127.0.0.1:1"]


def test_a_users_file_naming_a_bad_key_is_refused_too(pki, tmp_path):
    """The checks read the resulting configuration, so TLS files named in --zenoh-config count too."""
    conf = zenoh.Config()
    conf.insert_json5("transport/link/tls", json.dumps(tls.client_tls(
        tls.TlsFiles(pki["run"]["hub1"].ca, pki["run"]["hub1"].cert, tmp_path / "nope.key"))))
    with pytest.raises(ConfigError, match="nope.key: private key does not exist"):
        checked(conf, role="hub1", insecure=False)


def test_acl_tls_writes_a_run_pki_and_a_router_config_on_tls(tmp_path):
    out = mrta("acl", "--graph", "ring", "--run", "demo", "--tls", "--credentials-dir", str(tmp_path / "c"),
               "--router-name", "router", "--router-name", "10.213.0.1")
    assert out.returncode == 0, out.stderr
    conf = json.loads(out.stdout)
    assert conf["listen"]["endpoints"][0].startswith("tls/")
    link = conf["transport"]["link"]["tls"]
    assert link["enable_mtls"] and Path(link["listen_certificate"]).is_file()
    assert Path(conf["transport"]["auth"]["usrpwd"]["dictionary_file"]).is_absolute()
    hub1 = next(s for s in conf["access_control"]["subjects"] if s["id"] == "hub1")
    assert hub1 == {"id": "hub1", "usernames": ["hub1"], "cert_common_names": ["hub1"]}
    c = tmp_path / "c"
    for f in c.iterdir():
        secret = f.suffix in (".key", ".credentials", ".txt")
        assert (stat.S_IMODE(f.stat().st_mode) == 0o600) == secret, f
    router = tls.check_identity(c / "ca.pem", c / "router.pem", c / "router.key", role="router")
    from cryptography import x509
    names = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert names.get_values_for_type(x509.DNSName) == ["router"]
    assert [str(a) for a in names.get_values_for_type(x509.IPAddress)] == ["10.213.0.1"]
    assert mrta("acl", "--tls").returncode == 2


def test_a_unix_socket_never_leaves_this_machine():
    """mrta run's watcher reaches a router over its Unix socket (also across network namespaces)."""
    parser = argparse.ArgumentParser()
    add_connection_flags(parser)
    session_config(parser.parse_args(["--connect", "unixsock-stream//tmp/mrta-x/router.sock", "--run", "r"]))
