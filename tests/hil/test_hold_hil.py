"""A hold from the ground in the HIL dry run: the real service (`companion run`) against
`sim serve` (PX4 over MAVLink on UDP, NatNet), commanded over a real Zenoh session on loopback
(the shipped robot and ground configs, user/password, the ACL).

- hold, then a mission: the core holds (failsafe_hold), the service waits in the hold, takes
  the ground's mission and flies it to its end (it used to count the hold as the mission's end
  and land at once, refusing the mission);
- hold, nothing sent: the service holds `live.hold_wait_s`, then lands and ends the flight,
  saying why;
- hold mid-leg, then resume: the mission goes on from where it stopped and is flown to its end
  (a resume sent before the hold is refused: nothing to resume).
"""

import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import orjson
import pytest

from companion.adapters.zenoh import build_config, keys, open_session
from companion.logging.reader import read_log
from sim.hil_metrics import skip_unless_real_time
from sim.peers import start_serve

ROOT = Path(__file__).resolve().parents[2]
ZCONF = ROOT / "configs" / "zenoh"
PASSWORD = "op-secret"
K = keys("chatpm", "chatpm-1")
MISSION = "mission=[{kind: hover, target_w: [0, 0, 1], duration_s: 60}]"  # outlives the test
TARGET = [0.4, 0.3, 1.2]  # where the ground's mission goes


def _command(session, kind: str, body: dict) -> dict | None:
    for reply in session.get(K[f"cmd/{kind}"], payload=orjson.dumps(body), timeout=5.0):
        assert reply.ok is not None, reply.err
        return orjson.loads(reply.ok.payload.to_bytes())
    return None


class _Ground:
    """The operator's side: a session as user gcs, the mode telemetry followed."""

    def __init__(self, conf_dir: Path, endpoint: str, svc: subprocess.Popen):
        cfg = build_config(conf_dir / "ground.json5", connect=[endpoint], user="gcs",
                           password=PASSWORD)
        deadline = time.monotonic() + 60
        while True:  # the service imports, then opens its session before it flies
            try:
                self.session = open_session(cfg, "test ground")
                break
            except ConnectionError:
                assert svc.poll() is None, svc.communicate()[0]
                assert time.monotonic() < deadline, "the service never listened"
                time.sleep(0.2)
        self.mode = None
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(K["mode"], self._on_mode)

    def _on_mode(self, s) -> None:
        with self._lock:
            self.mode = orjson.loads(s.payload.to_bytes())["mode"]

    def wait_mode(self, mode: str, timeout_s: float, svc: subprocess.Popen) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                if self.mode == mode:
                    return
            assert svc.poll() is None, f"the service ended in {self.mode}"
            assert time.monotonic() < deadline, f"no {mode} within {timeout_s} s ({self.mode})"
            time.sleep(0.05)

    def close(self) -> None:
        self._sub.undeclare()
        self.session.close()


def _fly(tmp_path, hold_wait_s: float, then: tuple[str, dict] | None, mission: str = MISSION,
         before: tuple[str, dict] | None = None, hold_after_s: float = 2.0):
    """Fly `mission` (the long hover); once aerial, the ground sends `before` if given, then
    hold after `hold_after_s`, then (after a second in the hold) `then` (a command kind and
    its body) if given. Returns the service's output, its exit code, the answers, the log and
    the truth."""
    for name in ("robot-peer.json5", "ground.json5"):
        shutil.copy(ZCONF / name, tmp_path)
    (tmp_path / "credentials.txt").write_text(f"gcs:{PASSWORD}\n")
    with socket.socket() as s:  # a free TCP port for the robot's Zenoh listener
        s.bind(("127.0.0.1", 0))
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    log = tmp_path / "run.mcap"
    sim, run, truth = start_serve(tmp_path, "nominal-hover", 1, mission, 120)
    svc = ground = None
    answers = []
    try:
        svc = subprocess.Popen(
            run + ["--set", f"live.hold_wait_s={hold_wait_s}",
                   "--set", "live.ground.enabled=true",
                   "--set", f"live.ground.zenoh_config={tmp_path / 'robot-peer.json5'}",
                   "--set", f"live.ground.listen=[{ep}]", "--log", str(log)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        ground = _Ground(tmp_path, ep, svc)
        ground.wait_mode("aerial", 60, svc)
        if before is not None:
            answers.append(_command(ground.session, *before))
        time.sleep(hold_after_s)  # settled in the hover (or flying the mission's leg)
        answers.append(_command(ground.session, "mode", {"request": "hold", "id": "h"}))
        ground.wait_mode("failsafe_hold", 10, svc)
        if then is not None:
            time.sleep(1.0)  # a pause in the hold, as an operator takes
            answers.append(_command(ground.session, *then))
        out, _ = svc.communicate(timeout=120)
    finally:
        if ground is not None:
            ground.close()
        if svc is not None and svc.poll() is None:
            svc.kill()
            svc.communicate()
        sim.terminate()
        sim.communicate(timeout=30)
    skip_unless_real_time(truth)
    return out, svc.returncode, answers, log, truth


def _events(log):
    modes = [(m.header.stamp_ns, m.previous, m.mode, m.reason)
             for _t, _s, m in read_log(log, topics={"/out/mode_event"})]
    service = [(m.header.stamp_ns, m.kind, m.detail)
               for _t, _s, m in read_log(log, topics={"/service/event"})
               if m.kind.startswith("hold_")]
    return modes, service


def _truth_at(truth, t0_ns: int, t1_ns: int) -> np.ndarray:
    tr = np.load(truth)
    sel = (tr["t_ns"] >= t0_ns) & (tr["t_ns"] <= t1_ns)
    return tr["p_w"][sel]


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_ground_mission_taken_in_the_hold_is_flown(tmp_path):
    mission = {"id": "after-hold", "tasks": [
        {"kind": "goto", "target_w": TARGET, "speed_mps": 0.3},
        {"kind": "hover", "target_w": TARGET, "duration_s": 3.0}]}
    out, code, answers, log, truth = _fly(tmp_path, 60.0, ("mission", mission))
    assert code == 0, out
    assert [a["accepted"] for a in answers] == [True, True], answers
    assert "failsafe_hold: holding up to 60 s for a ground mission" in out, out
    assert "mission complete" in out and "without a ground mission" not in out, out
    modes, service = _events(log)
    seq = [(a, b) for _t, a, b, _r in modes]
    i = seq.index(("aerial", "failsafe_hold"))
    assert seq[i + 1:] == [("failsafe_hold", "aerial"), ("aerial", "landing")], modes
    assert "ground mission 'after-hold' accepted" in modes[i + 1][3]
    assert modes[-1][3] == "mission complete"
    assert [k for _t, k, _d in service] == ["hold_wait"]  # never timed out
    diags = [(d.kind, d.detail) for _t, _s, d in read_log(log, topics={"/out/diag"})
             if d.kind.startswith("mission_")]
    assert diags and diags[-1][0] == "mission_accepted" and "in failsafe_hold" in diags[-1][1]
    # flown: over the last hover's final second the vehicle is at the mission's target
    # (a 0.5 m leg away from the hold), not where it held
    t_land = modes[-1][0]
    p = _truth_at(truth, t_land - 1_000_000_000, t_land)
    assert len(p) > 0
    assert np.linalg.norm(p - TARGET, axis=1).max() < 0.1, p[[0, -1]]


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_hold_without_a_ground_mission_lands_after_hold_wait_s(tmp_path):
    out, code, answers, log, truth = _fly(tmp_path, 3.0, None)
    assert code == 0, out
    assert answers[0]["accepted"] is True, answers
    assert "held 3 s in failsafe_hold without a ground mission: landing" in out, out
    assert "mission complete" not in out, out
    modes, service = _events(log)
    seq = [(a, b) for _t, a, b, _r in modes]
    i = seq.index(("aerial", "failsafe_hold"))
    assert seq[i + 1:] == [("failsafe_hold", "landing")], modes
    assert "without a ground mission" in modes[-1][3]
    assert [k for _t, k, _d in service] == ["hold_wait", "hold_over"]
    t_hold, t_land = modes[i][0], modes[-1][0]
    # it waited in the hold (a loaded host may stretch the wait, never shorten it)...
    assert t_land - t_hold >= 3.0e9
    # ...holding where it was (clear of nothing: the point it held at the request)
    p = _truth_at(truth, t_hold, t_land)
    assert np.linalg.norm(p - p[0], axis=1).max() < 0.1


RESUMED = [0.6, 0.0, 1.0]  # the leg's end, where the mission's last hover is
LEG = ("mission=[{kind: hover, target_w: [0, 0, 1], duration_s: 2},"
       f" {{kind: goto, target_w: {RESUMED}, speed_mps: 0.2}},"
       f" {{kind: hover, target_w: {RESUMED}, duration_s: 2}}]")


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_resume_in_the_hold_flies_the_paused_mission_to_its_end(tmp_path):
    out, code, answers, log, truth = _fly(
        tmp_path, 60.0, ("mode", {"request": "resume", "id": "r"}), mission=LEG,
        before=("mode", {"request": "resume", "id": "early"}), hold_after_s=3.0)
    assert code == 0, out
    early, hold, resume = answers
    assert not early["accepted"] and early["id"] == "early", early
    assert early["reason"] == "resume: nothing to resume: flying the mission (in aerial)"
    assert hold["accepted"] and resume["accepted"] and resume["reason"] == "resume requested"
    assert "mission complete" in out and "without a ground mission" not in out, out
    modes, service = _events(log)
    seq = [(a, b) for _t, a, b, _r in modes]
    i = seq.index(("aerial", "failsafe_hold"))
    assert seq[i + 1:] == [("failsafe_hold", "aerial"), ("aerial", "landing")], modes
    assert "from where it stopped" in modes[i + 1][3], modes[i + 1]
    assert modes[-1][3] == "mission complete"
    assert [k for _t, k, _d in service] == ["hold_wait"]  # never timed out
    diags = [d.kind for _t, _s, d in read_log(log, topics={"/out/diag"})
             if d.kind.startswith("resume_")]
    assert diags == ["resume_accepted"]  # the early one never reached the core
    # the paused mission flown on: over the last hover's final second the vehicle is at the
    # leg's end (the hold was at most 0.6 m short of it), not where it held
    t_land = modes[-1][0]
    p = _truth_at(truth, t_land - 1_000_000_000, t_land)
    assert len(p) > 0
    assert np.linalg.norm(p - RESUMED, axis=1).max() < 0.1, p[[0, -1]]
    t_hold = modes[i][0]
    assert np.linalg.norm(_truth_at(truth, t_hold, t_hold + 500_000_000)[0] - RESUMED) > 0.15
