"""`vchain run --secure` against a rogue client: every attempt refused by Zenoh, and the run unchanged by it."""
from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

import pytest
import zenoh

from tools.recording.reader import read_recording
from world.protocol.session import SessionError, free_port, open_session, session_config
from world import protocol as wire
from tools.recording.reader import RECORDING_EPOCH_NS
from world.protocol.scenario import load as load_scenario

from .conftest import start, vchain, wait_until

pytestmark = pytest.mark.integration

SEED, ROBOTS = 7, "3"


class Heard:
    """What one subscriber received, by key."""

    def __init__(self):
        self.keys: list[str] = []
        self.lock = threading.Lock()

    def __call__(self, sample) -> None:
        with self.lock:
            self.keys.append(str(sample.key_expr))


def _payloads_by_key(recording, keys: wire.Keys, before_ns: int) -> dict[str, list[bytes]]:
    """The run's own messages (not the Foxglove channels drawn from them) logged before a simulated time,
    but progress (it carries wall-clock time)."""
    by_key: dict[str, list[bytes]] = {}
    for topic, log_ns, payload in read_recording(recording):
        if topic.startswith(keys.ns + "/") and topic != keys.progress and log_ns < before_ns:
            by_key.setdefault(topic, []).append(payload)
    return by_key


def _login(path, endpoint: str, wait: float = 10.0):
    return open_session(session_config("client", connect=[endpoint], config_file=path), wait)


def _refused(config_file, endpoint: str) -> bool:
    try:
        _login(config_file, endpoint, wait=0.0).close()
    except SessionError:
        return True
    return False


def _rogue_as_r0(session, keys: wire.Keys) -> dict:
    """Logged in with r0's own credentials: read r1's observations, drive r1, change values, pose as r1 and r5."""
    other_obs, wide_obs, events = Heard(), Heard(), Heard()
    remote = zenoh.Locality.REMOTE   # not the rogue's own puts, delivered inside its session
    session.declare_subscriber(keys.obs("r1"), other_obs, allowed_origin=remote)
    session.declare_subscriber(f"{keys.ns}/robot/*/obs", wide_obs, allowed_origin=remote)
    session.declare_subscriber(keys.all_events, events, allowed_origin=remote)
    ticks: list[int] = []
    session.declare_subscriber(keys.obs("r0"), lambda s: ticks.append(wire.decode(s.payload.to_bytes()).tick))
    wait_until(lambda: ticks, 30, "r0's observations (which r0's login may read)")
    block = zenoh.CongestionControl.BLOCK
    for tick in range(ticks[-1], ticks[-1] + 40):   # commands for the ticks to come, as r1 would send them
        session.put(keys.cmd("r1"), wire.encode(wire.Command(tick, 0, "r1", 0.5, 1.0, -1, "rogue")),
                    congestion_control=block)
    session.put(keys.status("r1"), wire.encode(wire.AgentStatus(0, "r1", "vc", False, -1, (9.0,) * 8, 1e3, 0, 1)))
    session.put(keys.event("removal"), wire.encode(wire.RemovalEvent(0, "r1", "forged")))
    tokens = [session.liveliness().declare_token(keys.alive_robot(r)) for r in ("r1", "r5")]
    replies = list(session.get(keys.set_values, payload=wire.encode(wire.SetValues((1.0, 100.0))), timeout=1.0))
    time.sleep(1.0)   # time for anything let through to arrive
    for token in tokens:
        token.undeclare()
    return {"other_obs": list(other_obs.keys), "wide_obs": set(wide_obs.keys), "events": list(events.keys),
            "value_replies": replies}


@pytest.fixture
def runs():
    """`vchain run` processes, stopped with Ctrl-C at the end so that they stop their own children too."""
    started = []
    yield started
    for proc in started:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)


def test_secure_run_refuses_a_rogue_and_runs_as_without_it(tmp_path, runs):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = "test_secure"
    keys = wire.Keys(namespace)
    common = ("--robots", ROBOTS, "--seed", str(SEED), "--namespace", namespace)
    # Long enough to outlast the rogue however fast the machine; stopped with Ctrl-C once it is done.
    runs.append(run := start("run", "--secure", "--listen", endpoint, "--out", str(tmp_path / "secure"),
                                  "--sim-seconds", "3600", *common))
    secure_dir = wait_until(lambda: next((tmp_path / "secure").glob("*/secure/operator.json5"), None), 60,
                            "the run's logins").parent
    logins = ("operator", "recorder", "r0", "r1", "r2")
    assert {p.name for p in secure_dir.iterdir()} == {"credentials.txt", "world.json5", "ca.pem", *(
        f"{owner}{part}" for owner in ("world", *logins) for part in ("-cert.pem", "-key.pem")), *(
        f"{user}.json5" for user in logins)}
    assert all(p.stat().st_mode & 0o077 == 0 for p in [secure_dir, *secure_dir.iterdir()])

    with _login(secure_dir / "operator.json5", endpoint, 30.0) as operator:
        progress: list[wire.Progress] = []
        operator.declare_subscriber(keys.progress, lambda s: progress.append(wire.decode(s.payload.to_bytes())))
        wait_until(lambda: progress and progress[-1].phase == "running", 60, "the secure run to start")
        # The operator may change task values: it sets the ones they have, so the run itself stays the same.
        allowed = vchain("set-values", "circuit1=17", "circuit2=14", "--connect", endpoint, "--namespace",
                         namespace, "--zenoh-config", str(secure_dir / "operator.json5"), timeout=60)
        assert allowed.returncode == 0 and "values set" in allowed.stdout, allowed.stderr

        assert _refused(None, endpoint), "a client without credentials got in"
        wrong = tmp_path / "wrong.json5"
        wrong.write_text(json.dumps({"transport": {"auth": {"usrpwd": {"user": "r0", "password": "guess"}}}}))
        assert _refused(wrong, endpoint), "a wrong password got in"
        with _login(secure_dir / "r0.json5", endpoint) as rogue:
            seen = _rogue_as_r0(rogue, keys)
        assert progress[-1].phase == "running"

        assert seen["other_obs"] == [] and seen["events"] == []
        assert seen["wide_obs"] == {keys.obs("r0")}, "a wildcard subscription heard another robot"
        assert seen["value_replies"] == []
        with _login(secure_dir / "recorder.json5", endpoint) as recorder_login:
            assert list(recorder_login.get(keys.set_values, payload=wire.encode(wire.SetValues((1.0, 1.0))),
                                           timeout=1.0)) == []

    run.send_signal(signal.SIGINT)
    stdout, stderr = run.communicate(timeout=120)
    assert run.returncode == 0, stderr[-2000:]
    (run_dir,) = (tmp_path / "secure").iterdir()
    world_summary = json.loads((run_dir / "logs" / "world.log").read_text().strip().splitlines()[-1])
    assert world_summary["rejected"] == 0, "a rogue command reached the world"
    assert world_summary["robots"] == ["r0", "r1", "r2"]

    # The same seed without a rogue (in-process: the same bytes as over Zenoh), compared up to the tick
    # the secure run was stopped at.
    stopped_s = world_summary["ticks"] * load_scenario(None).clock.dt
    vchain("run", "--transport", "inproc", "--out", str(tmp_path / "plain"), "--sim-seconds", f"{stopped_s + 1:g}",
           *common, check=True, timeout=300)
    (plain_dir,) = (tmp_path / "plain").iterdir()
    before_ns = RECORDING_EPOCH_NS + round(stopped_s * 1e9)
    secure, plain = (_payloads_by_key(d / "run.mcap", keys, before_ns) for d in (run_dir, plain_dir))
    values_key = keys.event("values")
    assert len(secure.pop(values_key)) == len(plain.pop(values_key, [])) + 1   # the operator's one change
    assert secure.keys() == plain.keys()   # no r5, no forged keys
    for key in plain:
        assert secure[key] == plain[key], f"{key} differs from the run without the rogue"
    assert len(secure[keys.obs("r1")]) == world_summary["ticks"] > 20


def _with_tls(config_file, out, **tls) -> str:
    """A copy of a login's config with its TLS settings changed (None removes one)."""
    config = json.loads(config_file.read_text())
    link = config["transport"]["link"]["tls"]
    link.update(tls)
    config["transport"]["link"]["tls"] = {k: v for k, v in link.items() if v is not None}
    out.write_text(json.dumps(config))
    return out


def test_the_world_refuses_a_client_without_the_ca_or_with_another_cas_certificate(tmp_path, processes):
    from tools.run.certs import Authority
    from tools.run.security import write_secure_run

    namespace, endpoint = "test_tls", f"tcp/127.0.0.1:{free_port()}"
    secure = write_secure_run(tmp_path, wire.Keys(namespace), ["r0"])
    processes.append(start("world", "--robots", "1", "--namespace", namespace, "--listen", endpoint,
                           "--zenoh-config", str(secure.world_config)))
    login = secure.client_configs["r0"]
    with _login(login, endpoint, 30.0) as session:   # the login as made: TLS to the world (tcp/ became tls/)
        assert wait_until(lambda: list(session.liveliness().get(wire.Keys(namespace).alive_world, timeout=1.0)),
                          10, "the world's token")
    forged = Authority("another CA").issue("r0")
    (tmp_path / "forged-cert.pem").write_bytes(forged.certificate)
    (tmp_path / "forged-key.pem").write_bytes(forged.private_key)
    cases = {
        "no CA": _with_tls(login, tmp_path / "no-ca.json5", root_ca_certificate=None),
        "another CA's certificate": _with_tls(login, tmp_path / "forged.json5",
                                              connect_certificate=str(tmp_path / "forged-cert.pem"),
                                              connect_private_key=str(tmp_path / "forged-key.pem")),
        "no certificate": _with_tls(login, tmp_path / "no-cert.json5", connect_certificate=None,
                                    connect_private_key=None, enable_mtls=None),
    }
    for what, config_file in cases.items():
        tls_endpoint = "tls/" + endpoint[4:]   # a config without a CA keeps tcp/: ask for TLS by name
        assert _refused(config_file, tls_endpoint), f"a client with {what} got in"
    assert _refused(None, endpoint), "a clear TCP client got in"
