"""Link security, the material: the test PKI (a CA and one identity per role), the session
configs built on it (TLS with mutual authentication, passwords, access-control lists) as Zenoh
loads them, and the generated example configs of docs/examples/."""

from __future__ import annotations

import datetime
import json
import stat

import pytest
import zenoh
from conftest import REPO, free_port
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from security_helpers import WORLD
from security_helpers import pki as pki  # fixtures: pytest finds them in this module's namespace
from security_helpers import tls_available as tls_available  # autouse: without TLS, this module skips

from harness import net
from harness.net.examples import write_examples
from protocol import keys, transport

# -- the PKI ---------------------------------------------------------------------------------------


def test_gen_certs_makes_a_ca_and_a_distinct_identity_per_role(pki):
    directory, paths = pki
    assert {p.name for p in paths.values()} == {
        "ca.pem",
        "ca-key.pem",
        "world.pem",
        "world-key.pem",
        "controller.pem",
        "controller-key.pem",
        "router.pem",
        "router-key.pem",
        "intruder.pem",
        "intruder-key.pem",
        "observer.pem",
        "observer-key.pem",
    }
    ca = x509.load_pem_x509_certificate(paths["ca"].read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    cns = {}
    for name in ("world", "controller", "router", "intruder", "observer"):
        cert = x509.load_pem_x509_certificate(paths[name].read_bytes())
        cert.verify_directly_issued_by(ca)
        cns[name] = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert san.get_values_for_type(x509.DNSName) == ["localhost"]
        assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
        usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(usage)
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        assert cert.not_valid_after_utc - datetime.datetime.now(datetime.UTC) > datetime.timedelta(days=364)
        assert stat.S_IMODE(paths[f"{name}_key"].stat().st_mode) == 0o600
    assert cns == {
        "world": "catchlab-world",
        "controller": "catchlab-controller",
        "router": "catchlab-router",
        "intruder": "catchlab-intruder",
        "observer": "catchlab-observer",
    }
    assert stat.S_IMODE(paths["ca_key"].stat().st_mode) == 0o600


def test_gen_certs_refuses_to_overwrite_and_rejects_bad_arguments(tmp_path):
    paths = net.gen_certs(tmp_path, router_cn=None, hosts=("world.example", "10.0.0.7"), days=2)
    assert "router" not in paths
    san = (
        x509.load_pem_x509_certificate(paths["world"].read_bytes())
        .extensions.get_extension_for_class(x509.SubjectAlternativeName)
        .value
    )
    assert san.get_values_for_type(x509.DNSName) == ["world.example"]
    with pytest.raises(FileExistsError, match="would overwrite .*ca.pem"):
        net.gen_certs(tmp_path)
    before = paths["ca"].read_bytes()
    net.gen_certs(tmp_path, overwrite=True)
    assert paths["ca"].read_bytes() != before
    with pytest.raises(ValueError, match="days must be >= 1, got 0"):
        net.gen_certs(tmp_path / "a", days=0)
    with pytest.raises(ValueError, match="its own non-empty Common Name"):
        net.gen_certs(tmp_path / "b", world_cn="same", controller_cn="same")
    with pytest.raises(ValueError, match="identity name must be"):
        net.gen_certs(tmp_path / "c", extra=("../evil",))
    with pytest.raises(ValueError, match="'world' is already one of"):
        net.gen_certs(tmp_path / "d", extra=("world",))


# -- the configs -----------------------------------------------------------------------------------


def test_the_configs_load_in_zenoh_and_refuse_what_is_not_secured(pki, tmp_path):
    directory, paths = pki
    users = directory / "users.txt"
    configs = {
        "world": net.world_config(directory, listen=["tls/127.0.0.1:7447"], dictionary_file=users),
        "controller": net.controller_config(
            directory, connect=["tls/127.0.0.1:7447"], user="controller", password="pw"
        ),
        "router": net.router_config(directory, listen=["tls/0.0.0.0:7447"], dictionary_file=users),
    }
    for name, config in configs.items():
        path = net.write_config(tmp_path / f"{name}.json5", config)
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        loaded = transport.zenoh_config(mode=None, config_file=path)
        tls = json.loads(loaded.get_json("transport/link/tls"))
        assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == str(paths["ca"])
        assert tls["listen_certificate"] == str(paths[name]) == tls["connect_certificate"]
        assert json.loads(loaded.get_json("access_control/default_permission")) == "deny"
        assert json.loads(loaded.get_json("scouting/multicast/enabled")) is False  # the project's own defaults
        assert json.loads(loaded.get_json("transport/link/tx/lease")) == transport.LINK_LEASE_MS
    world_acl = configs["world"]["access_control"]
    assert world_acl["subjects"][0] == {
        "id": "controller",
        "cert_common_names": ["catchlab-controller"],
        "usernames": ["controller"],
    }
    commands = [r for r in world_acl["rules"] if keys.robot_command(WORLD) in r["key_exprs"]]
    assert [(r["id"], r["messages"], r["flows"]) for r in commands] == [("controller-puts", ["put"], ["ingress"])]
    assert configs["controller"]["access_control"]["subjects"] == [
        {"id": "world", "cert_common_names": ["catchlab-world"]}
    ]

    with pytest.raises(ValueError, match="only tls/<host>:<port> endpoints are secured, got 'tcp/127.0.0.1:7447'"):
        net.world_config(directory, listen=["tcp/127.0.0.1:7447"])
    with pytest.raises(ValueError, match="user and password go together"):
        net.controller_config(directory, user="controller")
    with pytest.raises(ValueError, match="missing .*nobody.pem"):
        net.session_config(directory, "nobody")
    with pytest.raises(ValueError, match="dictionary_file: no file"):
        net.world_config(directory, dictionary_file=tmp_path / "absent.txt")
    with pytest.raises(ValueError, match="role must be 'world' or 'controller', got 'robot'"):
        net.access_control({"robot": net.WORLD})
    with pytest.raises(ValueError, match="world id: 'a/b' is not one Zenoh key chunk"):
        net.world_config(directory, world_ids=["a/b"])
    with pytest.raises(ValueError, match="users: 'a b' is not a user name"):
        net.write_users_file(tmp_path / "u.txt", {"a b": "pw"})
    # With only TLS allowed, a plain endpoint given on the command line fails loudly, not silently.
    path = net.write_config(tmp_path / "w.json5", configs["world"])
    with pytest.raises(zenoh.ZError, match="(?i)unsupported protocol: tcp"):
        zenoh.open(transport.zenoh_config(mode=None, listen=[f"tcp/127.0.0.1:{free_port()}"], config_file=path)).close()


def test_the_example_configs_are_generated_and_zenoh_reads_them(tmp_path):
    """docs/examples/ holds exactly what harness.net.examples writes (so the examples cannot drift
    from the builders), docs/security.md links every file, and Zenoh reads every config."""
    examples = REPO / "docs" / "examples"
    written = write_examples(tmp_path / "examples")
    assert sorted(p.name for p in examples.iterdir()) == sorted(p.name for p in written)
    guide = (REPO / "docs" / "security.md").read_text()
    for path in written:
        assert (examples / path.name).read_text() == path.read_text(), f"{path.name}: write it again, see {examples}"
        assert f"(examples/{path.name})" in guide, path.name
        if path.suffix == ".json5":
            zenoh.Config.from_json5(path.read_text())
