"""`--secure`'s credentials and access control as data: deny by default, each login only its own keys."""
from __future__ import annotations

import json
import stat
from pathlib import Path

import zenoh

from tools.run.security import (OPERATOR_USER, RECORDER_USER, Credentials, access_control, agent_rules,
                                write_secure_run)
from world import protocol as wire

KEYS = wire.Keys("vc")
DEPLOY = Path(__file__).resolve().parents[3] / "deploy" / "zenoh"


def _granted(rules: list[dict], flow: str, message: str) -> set[str]:
    return {k for r in rules if flow in r["flows"] and message in r["messages"] for k in r["key_exprs"]}


def test_an_agent_may_publish_hear_and_announce_only_its_own_keys():
    rules = agent_rules(KEYS, "r2")
    assert all(r["permission"] == "allow" for r in rules)
    assert _granted(rules, "ingress", "put") == {"vc/robot/r2/cmd", "vc/robot/r2/status"}
    assert _granted(rules, "ingress", "declare_subscriber") == {"vc/robot/r2/obs"}
    assert _granted(rules, "egress", "put") == {"vc/robot/r2/obs"}
    assert _granted(rules, "ingress", "liveliness_token") == {"vc/alive/robot/r2"}
    assert _granted(rules, "ingress", "query") == {"vc/world/config"}


def test_default_deny_and_one_subject_and_policy_per_login():
    acl = access_control(KEYS, ["r0", "r1"])
    assert acl["enabled"] and acl["default_permission"] == "deny"
    users = [s["usernames"] for s in acl["subjects"]]
    assert users == [["r0"], ["r1"], [RECORDER_USER], [OPERATOR_USER]]
    rule_ids = [r["id"] for r in acl["rules"]]
    assert len(rule_ids) == len(set(rule_ids))
    by_subject = {p["subjects"][0]: p["rules"] for p in acl["policies"]}
    assert not any("r1" in rule for rule in by_subject["login-r0"])
    rules = {r["id"]: r for r in acl["rules"]}
    operator = [rules[i] for i in by_subject["login-operator"]]
    recorder = [rules[i] for i in by_subject["login-recorder"]]
    assert _granted(operator, "ingress", "query") >= {"vc/world/set_values"}
    assert "vc/world/set_values" not in _granted(recorder, "ingress", "query")
    assert _granted(recorder, "ingress", "put") == set()   # the recorder publishes nothing


def test_zenoh_accepts_the_generated_access_control():
    config = zenoh.Config()
    config.insert_json5("access_control", json.dumps(access_control(KEYS, ["r0", "r1"])))
    assert json.loads(config.get_json("access_control/default_permission")) == "deny"


def test_the_run_files_are_private_and_hold_one_login_each(tmp_path):
    credentials = Credentials.generate(["r0", "r1"])
    assert len(set(credentials.passwords.values())) == 4
    secure = write_secure_run(tmp_path, KEYS, ["r0", "r1"], credentials)
    assert stat.S_IMODE(secure.directory.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in secure.directory.iterdir())
    lines = (secure.directory / "credentials.txt").read_text().splitlines()
    assert lines == [f"{u}:{p}" for u, p in credentials.passwords.items()]
    r1 = json.loads(secure.client_configs["r1"].read_text())
    assert r1["transport"]["auth"]["usrpwd"] == {"user": "r1", "password": credentials.passwords["r1"]}
    world = zenoh.Config.from_file(str(secure.world_config))
    assert json.loads(world.get_json("transport/auth/usrpwd/dictionary_file")).endswith("credentials.txt")


def test_a_base_config_is_kept_under_each_login(tmp_path):
    base = tmp_path / "base.json5"
    base.write_text("{ transport: { link: { tx: { lease: 4321 } } } }")
    secure = write_secure_run(tmp_path, KEYS, ["r0"], base=base)
    for path in [secure.world_config, *secure.client_configs.values()]:
        assert json.loads(zenoh.Config.from_file(str(path)).get_json("transport/link/tx/lease")) == 4321


def test_the_deploy_template_says_what_the_generator_says():
    def normal(acl):
        return (sorted(json.dumps(r, sort_keys=True) for r in acl["rules"]),
                sorted(json.dumps(s, sort_keys=True) for s in acl["subjects"]),
                sorted(json.dumps({**p, "rules": sorted(p["rules"])}, sort_keys=True) for p in acl["policies"]))
    template = json.loads(str(zenoh.Config.from_file(str(DEPLOY / "world-secure.json5"))))["access_control"]
    generated = json.loads(str(zenoh.Config.from_json5(json.dumps({"access_control": access_control(KEYS, ["r0"])}))))
    assert normal(template) == normal(generated["access_control"])


def test_each_login_has_its_own_certificate_from_the_runs_ca_and_the_world_its_hosts(tmp_path):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    secure = write_secure_run(tmp_path, KEYS, ["r0"], world_hosts=["10.0.0.1", "world.lab"])
    ca = x509.load_pem_x509_certificate((secure.directory / "ca.pem").read_bytes())
    for owner in ("world", "r0", RECORDER_USER, OPERATOR_USER):
        cert = x509.load_pem_x509_certificate((secure.directory / f"{owner}-cert.pem").read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == owner
        assert b"PRIVATE KEY" in (secure.directory / f"{owner}-key.pem").read_bytes()
    world = x509.load_pem_x509_certificate((secure.directory / "world-cert.pem").read_bytes())
    names = world.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(ip) for ip in names.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "::1", "10.0.0.1"}
    assert set(names.get_values_for_type(x509.DNSName)) == {"localhost", "world.lab"}
    assert not list(secure.directory.glob("ca-key*")), "the CA's key must never be written"
    r0 = zenoh.Config.from_file(str(secure.client_configs["r0"]))
    assert json.loads(r0.get_json("transport/link/tls/connect_certificate")).endswith("r0-cert.pem")
    assert json.loads(zenoh.Config.from_file(str(secure.world_config)).get_json("transport/link/tls/enable_mtls"))


def test_a_tls_config_turns_every_tcp_endpoint_into_tls(tmp_path):
    from world.protocol.session import session_config

    secure = write_secure_run(tmp_path, KEYS, ["r0"])
    client = session_config("client", connect=["tcp/127.0.0.1:7447"], config_file=secure.client_configs["r0"])
    assert json.loads(client.get_json("connect/endpoints")) == ["tls/127.0.0.1:7447"]
    world = session_config("router", listen=["tcp/0.0.0.0:7447"], config_file=secure.world_config)
    assert json.loads(world.get_json("listen/endpoints")) == ["tls/0.0.0.0:7447"]
    plain = session_config("client", connect=["tcp/127.0.0.1:7447"])
    assert json.loads(plain.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
