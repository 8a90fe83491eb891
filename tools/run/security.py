"""`vchain run --secure`: per-run credentials, TLS certificates and the world router's Zenoh access control.

Builders return dicts (Zenoh json5 configs); only `write_secure_run` touches files, all of them mode 0600.
"""
from __future__ import annotations

import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from world import protocol as wire

RECORDER_USER = "recorder"
OPERATOR_USER = "operator"
SECURE_DIR = "secure"
DICTIONARY_FILE = "credentials.txt"
CA_FILE = "ca.pem"
WORLD = "world"
LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "::1")   # names the world's certificate always carries


@dataclass(frozen=True)
class Credentials:
    """One login per agent (named by its robot id), one for the recorder, one for the operator."""
    passwords: dict[str, str]   # user -> password

    @classmethod
    def generate(cls, robot_ids: list[str]) -> "Credentials":
        users = [*robot_ids, RECORDER_USER, OPERATOR_USER]
        return cls({user: secrets.token_urlsafe(24) for user in users})

    def dictionary(self) -> str:
        """The usrpwd dictionary file: one `user:password` a line."""
        return "".join(f"{user}:{password}\n" for user, password in self.passwords.items())


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": key_exprs}


def _reads_world(prefix: str, keys: wire.Keys) -> list[dict]:
    """What every login needs to find the world: its config query and its liveliness token."""
    return [
        _rule(f"{prefix}-config-query", "ingress", ["query"], [keys.config]),
        _rule(f"{prefix}-config-reply", "egress", ["reply"], [keys.config]),
        _rule(f"{prefix}-world-watch", "ingress", ["declare_liveliness_subscriber", "liveliness_query"],
              [keys.alive_world]),
        _rule(f"{prefix}-world-token", "egress", ["liveliness_token", "reply"], [keys.alive_world]),
    ]


def agent_rules(keys: wire.Keys, robot_id: str) -> list[dict]:
    """Robot `robot_id` publishes its own command and status, hears only its own observations, says it is alive."""
    p = f"agent-{robot_id}"
    return [
        _rule(f"{p}-publish", "ingress", ["put"], [keys.cmd(robot_id), keys.status(robot_id)]),
        _rule(f"{p}-subscribe", "ingress", ["declare_subscriber"], [keys.obs(robot_id)]),
        _rule(f"{p}-receive", "egress", ["put"], [keys.obs(robot_id)]),
        _rule(f"{p}-alive", "ingress", ["liveliness_token"], [keys.alive_robot(robot_id)]),
        # A client's publisher sends only once it has heard of a matching subscriber (the world's
        # <ns>/robot/*/cmd, the recorder's <ns>/**): it must be told of subscriptions, which carry no data.
        _rule(f"{p}-hear-subscribers", "egress", ["declare_subscriber"], [keys.everything]),
        *_reads_world(p, keys),
    ]


def recorder_rules(keys: wire.Keys) -> list[dict]:
    """The recorder subscribes to everything and publishes nothing; it announces itself (the world waits for it)."""
    return [
        _rule("recorder-subscribe", "ingress", ["declare_subscriber"], [keys.everything]),
        _rule("recorder-receive", "egress", ["put"], [keys.everything]),
        _rule("recorder-alive", "ingress", ["liveliness_token"], [keys.alive_recorder]),
        *_reads_world("recorder", keys),
    ]


def operator_rules(keys: wire.Keys) -> list[dict]:
    """The operator (the spawner and `vchain set-values`) watches events, progress and the world's state (whose
    stamps time a run's distractions) and may change task values."""
    watched = [keys.all_events, keys.progress, keys.state]
    return [
        _rule("operator-subscribe", "ingress", ["declare_subscriber"], watched),
        _rule("operator-receive", "egress", ["put"], watched),
        _rule("operator-set-values", "ingress", ["query"], [keys.set_values]),
        _rule("operator-values-reply", "egress", ["reply"], [keys.set_values]),
        *_reads_world("operator", keys),
    ]


def access_control(keys: wire.Keys, robot_ids: list[str]) -> dict:
    """Deny by default; each login (matched by its username) gets exactly its own rules."""
    grants = {robot_id: agent_rules(keys, robot_id) for robot_id in robot_ids}
    grants[RECORDER_USER] = recorder_rules(keys)
    grants[OPERATOR_USER] = operator_rules(keys)
    rules, subjects, policies = [], [], []
    for user, user_rules in grants.items():
        rules += user_rules
        subjects.append({"id": f"login-{user}", "usernames": [user]})
        policies.append({"id": f"policy-{user}", "rules": [r["id"] for r in user_rules],
                         "subjects": [f"login-{user}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


@dataclass(frozen=True)
class TlsFiles:
    """Where one process's TLS material is: the run's CA, and its own certificate and key."""
    ca: Path
    certificate: Path
    private_key: Path


def router_config(keys: wire.Keys, robot_ids: list[str], dictionary_file: Path, tls: TlsFiles) -> dict:
    """The world's router: TLS with client certificates from the run's CA (mutual TLS), then every client must
    log in from the dictionary, then gets only its own rules."""
    link = {"root_ca_certificate": str(tls.ca), "listen_certificate": str(tls.certificate),
            "listen_private_key": str(tls.private_key), "enable_mtls": True}
    return {"transport": {"auth": {"usrpwd": {"dictionary_file": str(dictionary_file)}}, "link": {"tls": link}},
            "access_control": access_control(keys, robot_ids)}


def client_config(user: str, password: str, tls: TlsFiles) -> dict:
    """A login: the world is authenticated by the run's CA (and its name), the client by its own certificate."""
    link = {"root_ca_certificate": str(tls.ca), "connect_certificate": str(tls.certificate),
            "connect_private_key": str(tls.private_key), "enable_mtls": True, "verify_name_on_connect": True}
    return {"transport": {"auth": {"usrpwd": {"user": user, "password": password}}, "link": {"tls": link}}}


def _write_private(path: Path, text: str | bytes) -> None:
    """Create (or replace) a file readable by its owner only, never briefly world-readable."""
    if path.exists():
        path.unlink()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(text.encode() if isinstance(text, str) else text)


def write_certificates(directory: Path, users: list[str], world_hosts: list[str], days: int) -> dict[str, TlsFiles]:
    """A fresh CA (its key is never written: nothing else can be signed by it), the world's server certificate
    for its hosts and loopback, and one client certificate per login; by owner ("world" or a user)."""
    from tools.run.certs import Authority

    authority = Authority(days=days)
    ca = directory / CA_FILE
    _write_private(ca, authority.certificate_pem)
    hosts = list(dict.fromkeys([*LOOPBACK_HOSTS, *world_hosts]))
    issued = {WORLD: authority.issue(WORLD, hosts, server=True)}
    issued.update((user, authority.issue(user)) for user in users)
    files = {}
    for owner, pair in issued.items():
        files[owner] = TlsFiles(ca.resolve(), (directory / f"{owner}-cert.pem").resolve(),
                                (directory / f"{owner}-key.pem").resolve())
        _write_private(files[owner].certificate, pair.certificate)
        _write_private(files[owner].private_key, pair.private_key)
    return files


@dataclass(frozen=True)
class SecureRun:
    """Where a secure run's Zenoh configs are: the world's and one per login."""
    directory: Path
    world_config: Path
    client_configs: dict[str, Path]   # user -> config file


def merged(base: dict, extra: dict) -> dict:
    """`base` with `extra` laid over it, nested mappings merged key by key."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _base_config(base: Path | None) -> dict:
    """A --zenoh-config file as Zenoh read it (so json5 and defaults are Zenoh's own), to lay logins over."""
    if base is None:
        return {}
    from world.protocol.session import load_config_file

    return json.loads(str(load_config_file(base)))


def write_secure_run(run_dir: Path, keys: wire.Keys, robot_ids: list[str], credentials: Credentials | None = None,
                     base: Path | None = None, world_hosts: list[str] | None = None,
                     days: int | None = None) -> SecureRun:
    """Write the dictionary, the CA and certificates, the world's config and one client config per login into
    run_dir/secure (0700). The world's certificate names loopback and `world_hosts` (what clients connect to).

    With `base` (the run's --zenoh-config), every file is that config with the login laid over it.
    """
    from tools.run.certs import VALID_DAYS

    credentials = credentials or Credentials.generate(robot_ids)
    common = _base_config(base)
    directory = run_dir / SECURE_DIR
    directory.mkdir(mode=0o700, exist_ok=True)
    os.chmod(directory, 0o700)
    dictionary = directory / DICTIONARY_FILE
    _write_private(dictionary, credentials.dictionary())
    tls = write_certificates(directory, list(credentials.passwords), world_hosts or [], days or VALID_DAYS)
    world_config = directory / "world.json5"
    world = router_config(keys, robot_ids, dictionary.resolve(), tls[WORLD])
    _write_private(world_config, json.dumps(merged(common, world), indent=1))
    clients = {}
    for user, password in credentials.passwords.items():
        clients[user] = directory / f"{user}.json5"
        _write_private(clients[user], json.dumps(merged(common, client_config(user, password, tls[user])), indent=1))
    return SecureRun(directory, world_config, clients)
