"""The Zenoh ground link over real Zenoh sessions on loopback: the robot's GroundLink (a peer,
with the shipped configs/zenoh robot configs and their ACL) and ground clients as
companion-ground opens them; and `companion run` with the link enabled, commanded from the ground.
Random free ports; counts, never wall-clock timings."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import orjson
import pytest
import yaml

from companion.adapters.zenoh import GroundLink, build_config, keys, open_session
from companion.config.params import CompanionConfig
from companion.config.schema import load
from companion.core.clock import ManualClock, MonotonicClock
from companion.core.mailbox import Mailbox
from companion.core.missions import parse_tasks
from companion.logging.reader import read_log
from companion.msgs import (
    Header,
    MissionCommand,
    ModeEvent,
    ModeRequest,
    Outputs,
    StateEstimate,
    TickRecord,
)

ROOT = Path(__file__).resolve().parents[2]
ZCONF = ROOT / "configs" / "zenoh"
USERS = {"gcs": "op-secret", "safety": "stop-secret", "viewer": "look-secret"}
K = keys("chatpm", "chatpm-1")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def usrpwd_dir(tmp_path):
    """The shipped robot-peer.json5 and ground.json5 beside a credentials file."""
    for name in ("robot-peer.json5", "robot-router.json5", "ground.json5"):
        shutil.copy(ZCONF / name, tmp_path)
    (tmp_path / "credentials.txt").write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    return tmp_path


@pytest.fixture(scope="module")
def certs_dir(tmp_path_factory):
    """The shipped robot-mtls.json5 and ground-mtls.json5, certificates from the shipped script
    (robot, gcs, viewer from one CA; 'rogue' from another CA)."""
    d = tmp_path_factory.mktemp("mtls")
    shutil.copy(ZCONF / "robot-mtls.json5", d)
    shutil.copy(ZCONF / "ground-mtls.json5", d)
    script = str(ZCONF / "make-test-certs.sh")
    subprocess.run(["sh", script, str(d / "certs"), "chatpm-1", "gcs", "viewer"], check=True,
                   capture_output=True)
    subprocess.run(["sh", script, str(d / "rogue"), "other", "gcs"], check=True,
                   capture_output=True)
    return d


def robot_cfg(zenoh_config: Path, endpoint: str, **ground) -> CompanionConfig:
    return load(CompanionConfig, {"tick_hz": 250, "live": {"ground": {
        "enabled": True, "zenoh_config": str(zenoh_config), "listen": [endpoint], **ground}}})


def ground_session(conf_file: Path, endpoint: str, **kw):
    return open_session(build_config(conf_file, connect=[endpoint], **kw), "test ground")


class Robot:
    """A GroundLink served on its own event loop thread, putting into a real Mailbox."""

    def __init__(self, cfg: CompanionConfig, clock=None):
        self.mailbox = Mailbox()
        self.estops: list[str] = []
        self.link = GroundLink(cfg, clock or MonotonicClock(), on_estop=self.estops.append)
        self.loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._main, daemon=True)

    def _main(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.task = self.loop.create_task(self.link.run(self.mailbox.put))
        self.loop.call_soon(self._ready.set)
        with contextlib.suppress(asyncio.CancelledError):
            self.loop.run_until_complete(self.task)

    def __enter__(self) -> Robot:
        self._thread.start()
        assert self._ready.wait(10)
        return self

    def __exit__(self, *exc) -> None:
        self.loop.call_soon_threadsafe(self.task.cancel)
        self._thread.join(10)
        self.loop.close()

    def drain(self) -> list:
        """What the pipeline would get on the next tick (read on the loop's own thread)."""
        fut = asyncio.run_coroutine_threadsafe(self._drain(), self.loop)
        return fut.result(5)

    async def _drain(self) -> list:
        await asyncio.sleep(0.05)  # let call_soon_threadsafe deliveries run first
        return self.mailbox.drain(2**62)


def command(session, kind: str, body: dict, timeout: float = 2.0) -> dict | None:
    for reply in session.get(K[f"cmd/{kind}"], payload=orjson.dumps(body), timeout=timeout):
        assert reply.ok is not None, reply.err
        return orjson.loads(reply.ok.payload.to_bytes())
    return None


GOOD_MISSION = {"tasks": [{"kind": "goto", "target_w": [1.0, 0.5, 1.2], "speed_mps": 0.3},
                          {"kind": "hover", "target_w": [1.0, 0.5, 1.2], "duration_s": 2.0,
                           "arm_q_rad": [1.0, 0.5, -0.5, 0.2]}], "id": "m1"}


# ------------------------------------------------------------------------------ authentication
def test_wrong_or_missing_password_gets_no_session(usrpwd_dir):
    ep = f"tcp/127.0.0.1:{free_port()}"
    with Robot(robot_cfg(usrpwd_dir / "robot-peer.json5", ep)):
        with pytest.raises(ConnectionError, match="no Zenoh session"):
            ground_session(usrpwd_dir / "ground.json5", ep, user="gcs", password="wrong")
        with pytest.raises(ConnectionError, match="no Zenoh session"):
            ground_session(usrpwd_dir / "ground.json5", ep)  # no credentials at all
        with pytest.raises(ConnectionError, match="no Zenoh session"):
            ground_session(usrpwd_dir / "ground.json5", ep, user="mallory", password="x")
        s = ground_session(usrpwd_dir / "ground.json5", ep, user="gcs", password=USERS["gcs"])
        try:  # the right password does get one, and it is served
            assert command(s, "mode", {"request": "hold"})["accepted"] is True
        finally:
            s.close()


def test_mtls_without_a_valid_client_certificate_gets_no_session(certs_dir):
    ep = f"tls/127.0.0.1:{free_port()}"
    ground = certs_dir / "ground-mtls.json5"
    with Robot(robot_cfg(certs_dir / "robot-mtls.json5", ep)) as robot:
        conf = build_config(ground, connect=[ep])
        for key in ("transport/link/tls/connect_certificate",
                    "transport/link/tls/connect_private_key"):
            conf.insert_json5(key, "null")
        with pytest.raises(ConnectionError, match="no Zenoh session"):  # no certificate
            open_session(conf)
        conf = build_config(ground, connect=[ep])  # a certificate from another CA
        conf.insert_json5("transport/link/tls/connect_certificate",
                          orjson.dumps(str(certs_dir / "rogue" / "gcs.pem")).decode())
        conf.insert_json5("transport/link/tls/connect_private_key",
                          orjson.dumps(str(certs_dir / "rogue" / "gcs.key")).decode())
        with pytest.raises(ConnectionError, match="no Zenoh session"):
            open_session(conf)
        s = ground_session(ground, ep)  # CN gcs from the robot's CA: an operator
        try:
            assert command(s, "mode", {"request": "land"})["accepted"] is True
        finally:
            s.close()
        (msg,) = robot.drain()
        assert isinstance(msg, ModeRequest) and msg.request == "land"


def test_mtls_acl_matches_the_certificate_common_name(certs_dir):
    ep = f"tls/127.0.0.1:{free_port()}"
    ground = certs_dir / "ground-mtls.json5"
    with Robot(robot_cfg(certs_dir / "robot-mtls.json5", ep)) as robot:
        conf = build_config(ground, connect=[ep])
        conf.insert_json5("transport/link/tls/connect_certificate",
                          orjson.dumps(str(certs_dir / "certs" / "viewer.pem")).decode())
        conf.insert_json5("transport/link/tls/connect_private_key",
                          orjson.dumps(str(certs_dir / "certs" / "viewer.key")).decode())
        s = open_session(conf)  # a session (a valid certificate) but no command rights
        try:
            assert command(s, "estop", {"reason": "viewer"}) is None
        finally:
            s.close()
        assert robot.drain() == [] and robot.estops == []


# ------------------------------------------------------------------------------ access control
@pytest.mark.parametrize("robot_file", ["robot-peer.json5", "robot-router.json5"])
def test_unauthorised_key_command_is_dropped(usrpwd_dir, robot_file):
    ep = f"tcp/127.0.0.1:{free_port()}"
    with Robot(robot_cfg(usrpwd_dir / robot_file, ep)) as robot:
        conf = usrpwd_dir / "ground.json5"
        viewer = ground_session(conf, ep, user="viewer", password=USERS["viewer"])
        safety = ground_session(conf, ep, user="safety", password=USERS["safety"])
        try:
            # the viewer may command nothing; the safety pilot only the e-stop
            assert command(viewer, "mode", {"request": "land"}) is None
            assert command(viewer, "estop", {}) is None
            assert command(safety, "mission", GOOD_MISSION) is None
            assert command(safety, "mode", {"request": "land"}) is None
            assert robot.drain() == []
            assert robot.link.counters()["accepted"] == 0  # dropped before the link saw it
            answer = command(safety, "estop", {"reason": "drill", "id": "e1"})
            assert answer == {"accepted": True, "reason": "e-stop: landing now",
                              "command": "estop", "id": "e1"}
        finally:
            viewer.close()
            safety.close()
        (msg,) = robot.drain()
        assert isinstance(msg, ModeRequest) and msg.request == "land"
        assert "drill" in msg.reason and robot.estops == [msg.reason]


# ------------------------------------------------------------------------------ envelope
@pytest.mark.parametrize("task, reason", [
    ({"kind": "goto", "target_w": [5.0, 0.0, 1.0]}, "tasks[0].target_w [5.0, 0.0, 1.0] is "
     "outside the geofence"),
    ({"kind": "goto", "target_w": [0.0, 0.0, 1.0], "speed_mps": 2.0},
     "tasks[0].speed_mps 2.0 is above the envelope's 0.6 m/s"),
    ({"kind": "hover", "target_w": [0.0, 0.0, 1.0], "arm_q_rad": [0.0, 3.0, 0.0, 0.0]},
     "tasks[0].arm_q_rad[1] 3.0 is outside joint 2's limits [-2.6, 2.6] rad"),
    ({"kind": "circle", "center_w": [1.5, 0.0, 1.0], "radius_m": 0.8},
     "leaves the geofence"),
    ({"kind": "goto", "target_w": [0.0, 0.0, 1.0], "speed": 1.0}, "tasks[0].speed: unknown key"),
])
def test_out_of_envelope_command_is_rejected_with_its_reason(usrpwd_dir, task, reason):
    ep = f"tcp/127.0.0.1:{free_port()}"
    with Robot(robot_cfg(usrpwd_dir / "robot-peer.json5", ep)) as robot:
        s = ground_session(usrpwd_dir / "ground.json5", ep, user="gcs", password=USERS["gcs"])
        try:
            answer = command(s, "mission", {"tasks": [task], "id": "bad"})
        finally:
            s.close()
        assert answer["accepted"] is False and answer["id"] == "bad"
        assert reason in answer["reason"], answer["reason"]
        assert robot.drain() == []
        assert robot.link.counters()["rejected"] == 1


# ------------------------------------------------------------------------------ delivery
def test_accepted_commands_reach_the_mailbox(usrpwd_dir):
    ep = f"tcp/127.0.0.1:{free_port()}"
    with Robot(robot_cfg(usrpwd_dir / "robot-peer.json5", ep)) as robot:
        s = ground_session(usrpwd_dir / "ground.json5", ep, user="gcs", password=USERS["gcs"])
        try:
            a = command(s, "mission", {**GOOD_MISSION, "append": True})
            b = command(s, "mode", {"request": "hold", "reason": "wind"})
            c = command(s, "mode", {"request": "flip"})
        finally:
            s.close()
        assert a["accepted"] and a["id"] == "m1" and b["accepted"]
        assert c == {"accepted": False, "reason": "request 'flip' is not one of land, hold, resume",
                     "command": "mode", "id": ""}
        mission, hold = robot.drain()
        assert isinstance(mission, MissionCommand) and mission.append
        tasks, why = parse_tasks(mission.tasks)  # as the core takes them
        assert why is None and [t.kind for t in tasks] == ["goto", "hover"]
        assert tasks[0].target_w == (1.0, 0.5, 1.2)
        assert tasks[1].arm_q_rad == (1.0, 0.5, -0.5, 0.2)
        assert mission.header.source == "ground" and mission.command_id == "m1"
        assert isinstance(hold, ModeRequest) and (hold.request, hold.reason) == ("hold", "wind")
        assert hold.header.seq > mission.header.seq
        assert robot.estops == []


def test_a_link_without_a_running_service_accepts_nothing(usrpwd_dir):
    ep = f"tcp/127.0.0.1:{free_port()}"
    link = GroundLink(robot_cfg(usrpwd_dir / "robot-peer.json5", ep), MonotonicClock())
    link.open()  # serving queries, but no event loop to hand a command to
    try:
        s = ground_session(usrpwd_dir / "ground.json5", ep, user="gcs", password=USERS["gcs"])
        try:
            answer = command(s, "estop", {"id": "z"})
        finally:
            s.close()
    finally:
        link.close()
    assert answer == {"accepted": False, "reason": "the service is not running",
                      "command": "estop", "id": "z"}


# ------------------------------------------------------------------------------ telemetry
def _outputs(i: int) -> Outputs:
    h = Header(stamp_ns=i * 4_000_000, recv_ns=i * 4_000_000, seq=i, source="core")
    est = StateEstimate(header=h, p_w=(0.1 * i, 0.0, 1.0), v_w=(0.0, 0.0, 0.0),
                        q_wb=(1.0, 0.0, 0.0, 0.0), omega_b=(0.0, 0.0, 0.0),
                        bias_gyro_b=(0.0, 0.0, 0.0), bias_accel_b=(0.0, 0.0, 0.0),
                        pos_std_m=0.001, healthy=True, mocap_age_s=0.004)
    events = ()
    if i == 3:  # one failsafe, which the errors topic must carry
        events = (ModeEvent(header=h, previous="aerial", mode="failsafe_descend",
                            reason="estimator unhealthy"),)
    return Outputs(setpoint=None, joint_goals=None, estimate=est, debug=None,
                   record=TickRecord(header=h, tick=i, consumed=()), events=events)


@pytest.mark.parametrize("telemetry_hz, ticks, expected", [(50.0, 250, 50), (40.0, 260, 41)])
def test_telemetry_arrives_at_the_configured_rate(usrpwd_dir, telemetry_hz, ticks, expected):
    """Counted in ticks: at 250 Hz ticks, 50 Hz is every 5th; 40 Hz is 41 in 260 ticks."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    cfg = robot_cfg(usrpwd_dir / "robot-peer.json5", ep, telemetry_hz=telemetry_hz)
    got: dict[str, list] = {t: [] for t in ("state", "mode", "health", "errors")}
    lock = threading.Lock()
    complete = threading.Event()

    def on_sample(sample):
        topic = str(sample.key_expr).rsplit("/", 1)[1]
        with lock:
            got[topic].append(orjson.loads(sample.payload.to_bytes()))
            if all(len(v) >= expected for v in got.values()):
                complete.set()

    with Robot(cfg) as robot:
        s = ground_session(usrpwd_dir / "ground.json5", ep, user="viewer",
                           password=USERS["viewer"])
        try:
            sub = s.declare_subscriber(K["state"].rsplit("/", 1)[0] + "/**", on_sample)
            link = robot.link
            deadline = time.monotonic() + 20  # until the subscription has reached the robot
            while not all(p.matching_status.matching for p in link._pubs.values()):
                assert time.monotonic() < deadline, "the ground subscription never matched"
                time.sleep(0.01)
            published = 0
            for i in range(1, ticks + 1):
                published += link.on_tick(i * 4_000_000, _outputs(i), "aerial", 0,
                                          lambda i=i: {"ticks": i})
                time.sleep(0.001)  # ticks are paced in flight; DROP needs room
            assert published == expected
            assert complete.wait(10), {t: len(v) for t, v in got.items()}
            time.sleep(0.2)  # nothing beyond the expected count trickles in
            sub.undeclare()
        finally:
            s.close()
    assert {t: len(v) for t, v in got.items()} == dict.fromkeys(got, expected)
    # the first publication is on the first tick where floor(k * rate / tick_hz) reaches 1
    assert got["state"][0]["p_w"][0] == pytest.approx(0.1 * math.ceil(250 / telemetry_hz))
    assert got["mode"][-1]["mode"] == "aerial"
    assert got["health"][-1]["ground"]["published"] == expected - 1
    assert got["errors"][-1]["count"] == 1
    assert got["errors"][-1]["recent"] == [{"t_ns": 12_000_000, "source": "modes", "text":
                                            "aerial -> failsafe_descend: estimator unhealthy"}]
    assert got["mode"][-1]["last_event"]["mode"] == "failsafe_descend"


# ------------------------------------------------------------------------------ the ground CLI
def test_ground_cli_sends_and_reports(usrpwd_dir, tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    (tmp_path / "pw").write_text(USERS["gcs"] + "\n")
    (tmp_path / "mission.yaml").write_text(
        "mission:\n  - {kind: goto, target_w: [0, 0, 9]}\n")
    cli = [sys.executable, "-m", "companion.ground_cli", "--zenoh-config",
           str(usrpwd_dir / "ground.json5"), "--connect", ep, "--user", "gcs"]
    with Robot(robot_cfg(usrpwd_dir / "robot-peer.json5", ep)) as robot:
        ok = subprocess.run([*cli, "--password-file", str(tmp_path / "pw"), "land"],
                            capture_output=True, text=True, timeout=60)
        bad = subprocess.run([*cli, "--password-file", str(tmp_path / "pw"), "mission",
                              str(tmp_path / "mission.yaml")],
                             capture_output=True, text=True, timeout=60)
        watch = subprocess.Popen([*cli[:-2], "--user", "viewer", "watch", "mode", "health",
                                  "--count", "6"], env={**os.environ,
                                                       "CHATPM_ZENOH_PASSWORD": USERS["viewer"]},
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        i = 0
        while watch.poll() is None and i < 20_000:  # tick until it has seen its 6 samples
            i += 1
            robot.link.on_tick(i * 4_000_000, _outputs(i), "ready", 0, lambda: {"ticks": 0})
            time.sleep(0.002)
        watched = [orjson.loads(line) for line in watch.communicate(timeout=10)[0].splitlines()]
        (tmp_path / "pw").write_text("wrong\n")
        denied = subprocess.run([*cli, "--password-file", str(tmp_path / "pw"), "estop"],
                                capture_output=True, text=True, timeout=60)
        drained = robot.drain()
    assert ok.returncode == 0, ok.stderr
    assert orjson.loads(ok.stdout)["accepted"] is True
    assert bad.returncode == 2 and "outside the geofence" in orjson.loads(bad.stdout)["reason"]
    assert denied.returncode == 1 and "no Zenoh session" in denied.stderr
    assert [(type(m), m.request) for m in drained] == [(ModeRequest, "land")]
    assert watch.returncode == 0 and len(watched) == 6
    assert {w["topic"] for w in watched} == {"mode", "health"}
    assert all(w["data"]["mode"] == "ready" for w in watched if w["topic"] == "mode")


def test_ground_cli_resume_answers_with_the_cores_verdict(usrpwd_dir, tmp_path):
    """A resume is checked against what the core said on its last tick: refused with the
    core's reason when there is nothing to resume, taken (to the mailbox) in a hold."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    (tmp_path / "pw").write_text(USERS["gcs"] + "\n")
    cli = [sys.executable, "-m", "companion.ground_cli", "--zenoh-config",
           str(usrpwd_dir / "ground.json5"), "--connect", ep, "--user", "gcs",
           "--password-file", str(tmp_path / "pw"), "resume"]
    with Robot(robot_cfg(usrpwd_dir / "robot-peer.json5", ep)) as robot:
        robot.link.on_tick(4_000_000, _outputs(1), "aerial", 0, dict,
                           "nothing to resume: flying the mission (in aerial)")
        refused = subprocess.run(cli, capture_output=True, text=True, timeout=60)
        robot.link.on_tick(8_000_000, _outputs(2), "failsafe_hold", 0, dict, None)
        taken = subprocess.run([*cli, "--reason", "wind dropped"], capture_output=True,
                               text=True, timeout=60)
        drained = robot.drain()
    assert refused.returncode == 2, refused.stderr
    assert orjson.loads(refused.stdout)["reason"] == ("resume: nothing to resume: flying the "
                                                      "mission (in aerial)")
    assert taken.returncode == 0, taken.stderr
    assert [(type(m), m.request, m.reason) for m in drained] == [
        (ModeRequest, "resume", "wind dropped")]


# ------------------------------------------------------------------------------ in the service
def test_service_publishes_telemetry_and_obeys_a_ground_estop(tmp_path):
    """No PX4 or mocap answers, so the service waits for its estimator; an e-stop ends the run
    as the first SIGTERM does, and the log says why."""
    shutil.copy(ZCONF / "robot-peer.json5", tmp_path)
    shutil.copy(ZCONF / "ground.json5", tmp_path)
    (tmp_path / "credentials.txt").write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    ep = f"tcp/127.0.0.1:{free_port()}"
    cfg = {
        "tick_hz": 250, "require_offboard": True,
        "live": {
            "px4": {"url": f"udpin:127.0.0.1:{free_port()}", "connect_timeout_s": 60,
                    "preflight": False},
            "mocap": {"server": "127.0.0.1", "local": "127.0.0.1",
                      "command_port": free_port(), "data_port": free_port()},
            "use_servo_bus": False, "log_dir": str(tmp_path), "shutdown_grace_s": 10,
            "ground": {"enabled": True, "zenoh_config": str(tmp_path / "robot-peer.json5"),
                       "listen": [ep], "telemetry_hz": 25}},
        "mission": [{"kind": "hover", "target_w": [0, 0, 1], "duration_s": 5}]}
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(cfg))
    log_path = tmp_path / "flight.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "run", "--config",
                             str(tmp_path / "robot.yaml"), "--log", str(log_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    samples: dict[str, list] = {"health": [], "mode": [], "state": [], "errors": []}
    lock = threading.Lock()
    session = None
    try:
        deadline = time.monotonic() + 60
        while session is None:  # the service imports, then opens its session before flying
            try:
                session = ground_session(tmp_path / "ground.json5", ep, user="gcs",
                                         password=USERS["gcs"])
            except ConnectionError:
                assert proc.poll() is None, proc.communicate()[0]
                assert time.monotonic() < deadline, "the service never listened"
                time.sleep(0.2)

        def on_sample(s):
            with lock:
                samples[str(s.key_expr).rsplit("/", 1)[1]].append(
                    orjson.loads(s.payload.to_bytes()))

        sub = session.declare_subscriber("chatpm/chatpm-1/telemetry/**", on_sample)
        deadline = time.monotonic() + 30
        while len(samples["health"]) < 3:
            assert time.monotonic() < deadline, samples
            time.sleep(0.05)
        bad = command(session, "mission", {"tasks": [{"kind": "goto", "target_w": [0, 0, 7]}]})
        assert bad["accepted"] is False and "outside the geofence" in bad["reason"]
        deadline = time.monotonic() + 10  # the health telemetry counts it
        while True:
            with lock:
                if samples["health"][-1]["ground"]["rejected"] >= 1:
                    break
            assert time.monotonic() < deadline, samples["health"][-1]
            time.sleep(0.05)
        assert command(session, "mode", {"request": "hold"})["accepted"] is True
        answer = command(session, "estop", {"reason": "test drill", "id": "x1"})
        assert answer["accepted"] is True and answer["id"] == "x1"
        out, _ = proc.communicate(timeout=60)
        sub.undeclare()
    finally:
        if session is not None:
            session.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    assert "flight e-stop from the ground: test drill" in out, out
    with lock:
        health, modes_seen, errors = samples["health"][-1], samples["mode"], samples["errors"]
    assert health["ticks"] > 0 and health["fcu"] is None and health["log"]["failed"] is False
    assert health["ground"]["rejected"] >= 1
    # PX4 never armed: nothing to land or disarm, the run ends at once (no land_wait_s)
    assert modes_seen[0]["mode"] == "wait_estimator"  # no estimator: it never flew
    assert modes_seen[-1]["mode"] == "landing"  # the e-stop's land request reached the core
    assert any("outside the geofence" in e["text"] for e in errors[-1]["recent"])
    logged = [m for _, _, m in read_log(log_path, topics={"/in/mode_request"})]
    assert [(m.request, m.reason, m.header.source) for m in logged][:2] == [
        ("hold", "hold requested from the ground", "ground"),
        ("land", "e-stop from the ground: test drill", "ground")]
    assert isinstance(logged[0], ModeRequest)


# ------------------------------------------------------------------------------ a mission flown
def test_a_ground_mission_sent_over_zenoh_is_flown_in_the_simulator(usrpwd_dir, tmp_path):
    """Three mission commands go over a real Zenoh session through the robot's GroundLink (ACL,
    envelope) on the simulator's clock (5, 6 and 7 s), into the lockstep simulator's mailbox:
    a replacing waypoint mission, an appended return leg, and one whose attach/detach order is
    wrong, which only the core can see. The core flies the first two (logged as inputs, so the
    replay is exact) and refuses the third with its reason in the log."""
    from companion.config.schema import to_dict
    from companion.logging.writer import McapLog
    from companion.replay import replay
    from sim.engine import LockstepSim
    from sim.scenario import load_scenario

    wall = {"name": "wall", "point_w": [1.5, 0.0, 1.0], "inclination_deg": 90}
    ep = f"tcp/127.0.0.1:{free_port()}"
    clock = ManualClock()
    out_w, back_w = [0.5, 0.3, 1.2], [0.0, 0.0, 1.0]
    with Robot(_robot_with_surface(usrpwd_dir, ep, wall), clock) as robot:
        s = ground_session(usrpwd_dir / "ground.json5", ep, user="gcs", password=USERS["gcs"])
        try:
            clock.set(5_000_000_000)
            a = command(s, "mission", {"id": "out", "tasks": [
                {"kind": "goto", "target_w": out_w, "speed_mps": 0.3},
                {"kind": "hover", "target_w": out_w, "duration_s": 1.5}]})
            clock.set(6_000_000_000)
            b = command(s, "mission", {"id": "back", "append": True, "tasks": [
                {"kind": "goto", "target_w": back_w, "speed_mps": 0.3},
                {"kind": "hover", "target_w": back_w, "duration_s": 10.0}]})
            clock.set(7_000_000_000)
            c = command(s, "mission", {"id": "bad-order", "append": True, "tasks": [
                {"kind": "detach", "surface": "wall"}]})
        finally:
            s.close()
        sent = robot.drain()
    assert a["accepted"] and b["accepted"] and c["accepted"]  # the envelope passes all three
    assert [m.command_id for m in sent] == ["out", "back", "bad-order"]

    sc_path = tmp_path / "ground-mission.yaml"
    sc_path.write_text(yaml.safe_dump({
        "name": "ground-mission", "duration_s": 16, "start": {"p_w": [0, 0, 1]},
        "companion": {"surfaces": [wall],
                      "mission": [{"kind": "hover", "target_w": [0, 0, 1], "duration_s": 60}]}}))
    sc = load_scenario(str(sc_path))
    log_path = tmp_path / "ground-mission.mcap"
    log = McapLog(log_path, {"config": orjson.dumps(to_dict(sc.companion)).decode()},
                  sc.companion.log)
    sim = LockstepSim(sc, 2, log=log.write)
    for m in sent:
        sim.mailbox.put(m)
    try:
        result = sim.run()
    finally:
        log.close()

    tr = result.trace.arrays()
    t, p = tr["t"], tr["p_true"]
    i_out = (t > 8.5) & (t < 9.3)  # 0.58 m at 0.3 m/s from 5 s, then holding there
    assert np.abs(p[i_out] - out_w).max() < 0.05
    assert np.abs(p[t > 14.0] - back_w).max() < 0.05  # the appended leg flown back
    diags = [m for _t, _s, m in read_log(log_path, topics={"/out/diag"})]
    taken = [(d.kind, d.detail) for d in diags if d.kind.startswith("mission_")]
    assert [k for k, _ in taken] == ["mission_accepted", "mission_accepted", "mission_rejected"]
    assert "'bad-order' refused" in taken[2][1] and "detach while not attached" in taken[2][1]
    logged = [m for _t, _s, m in read_log(log_path, topics={"/in/mission"})]
    assert logged == sent  # logged as inputs, decoded back equal
    rep = replay(log_path)
    assert rep.mismatches == 0 and rep.missing_inputs == 0, rep.first


def _robot_with_surface(conf_dir, endpoint, surface) -> CompanionConfig:
    return load(CompanionConfig, {"tick_hz": 250, "surfaces": [surface], "live": {"ground": {
        "enabled": True, "zenoh_config": str(conf_dir / "robot-peer.json5"),
        "listen": [endpoint]}}})
