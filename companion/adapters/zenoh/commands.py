"""Ground commands: parse a payload, check it against the flight envelope, say yes or no and why.

Pure (no zenoh, no clock): `check(kind, payload, header, mode)` returns a `Verdict` holding the
input message to hand the pipeline when accepted, or the reason when rejected. Kinds:

    mission  {"tasks": [TASK, ...], "append": false, "id": "..."}   TASK: a config mission task
    mode     {"request": "land" | "hold" | "resume", "reason": "...", "id": "..."}
    estop    {"reason": "...", "id": "..."}                        never refused by the envelope

The envelope: every commanded position (goto/hover/attach targets, the circle's whole path, world
arm-tip goals) inside the geofence box; surfaces named by tasks known to the config; no task
faster than the trajectory limit (`reference.max_speed_mps`, which the trajectory would otherwise
clip silently); arm joint goals inside the arm's joint limits (`arm.q_min_rad`, `arm.q_max_rad`).
A goto flies a straight line and the box is convex, so a target inside keeps the whole line
inside. The order of attach and detach is the core's to check when it takes the mission.
A resume is checked against the core's own verdict of the last tick (`resume_refusal`: nothing
to resume, a failsafe's cause still present, landing; `companion/modes/pause.py`); the core
checks it again when it takes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import orjson

from companion.config.params import CompanionConfig, Task
from companion.config.schema import ConfigError, load, to_dict
from companion.modes import manager as modes
from companion.msgs import Header, MissionCommand, ModeRequest

KINDS = ("mission", "mode", "estop")
MODE_REQUESTS = ("land", "hold", "resume")


def task_json(t: Task) -> str:
    """A task as the message carries it: canonical JSON (sorted keys), every field spelt out."""
    return orjson.dumps(to_dict(t), option=orjson.OPT_SORT_KEYS).decode()


@dataclass(frozen=True, slots=True)
class Verdict:
    accepted: bool
    reason: str
    msg: ModeRequest | MissionCommand | None = None
    estop: bool = False
    command_id: str = ""

    def reply(self, kind: str) -> bytes:
        return orjson.dumps({"accepted": self.accepted, "reason": self.reason, "command": kind,
                             "id": self.command_id})


def refuse(v: Verdict, reason: str) -> Verdict:
    """A verdict turned into a rejection (the command passed its checks but cannot be queued)."""
    return Verdict(False, reason, command_id=v.command_id)


def _no(reason: str, command_id: str = "") -> Verdict:
    return Verdict(False, reason, command_id=command_id)


class Envelope:
    def __init__(self, cfg: CompanionConfig):
        g = cfg.live.ground
        self.lo, self.hi = g.geofence_min_w, g.geofence_max_w
        self.max_speed = cfg.reference.max_speed_mps
        self.q_min, self.q_max = cfg.arm.q_min_rad, cfg.arm.q_max_rad
        self.surfaces = {sf.name for sf in cfg.surfaces}
        self.max_tasks = g.max_tasks
        self.max_bytes = g.max_command_bytes

    def _box(self) -> str:
        return f"[{list(self.lo)}, {list(self.hi)}] m"

    def _outside(self, p: tuple[float, ...], lo=None, hi=None) -> bool:
        lo, hi = lo or p, hi or p
        return any(a < b0 or c > b1 for a, c, b0, b1 in zip(lo, hi, self.lo, self.hi,
                                                              strict=True))

    def task_problems(self, i: int, t: Task) -> list[str]:
        at = f"tasks[{i}]"
        out = []
        if t.kind in ("hover", "goto", "attach") and self._outside(t.target_w):
            out.append(f"{at}.target_w {list(t.target_w)} is outside the geofence {self._box()}")
        if t.kind == "circle":
            n = math.sqrt(sum(a * a for a in t.axis_w))
            if n < 1e-9:
                out.append(f"{at}.axis_w must not be zero")
            else:
                # axis-aligned bounding box of the circle: extent r*sqrt(1 - n_i^2) on axis i
                ext = [t.radius_m * math.sqrt(max(0.0, 1.0 - (a / n) ** 2)) for a in t.axis_w]
                lo = tuple(c - e for c, e in zip(t.center_w, ext, strict=True))
                hi = tuple(c + e for c, e in zip(t.center_w, ext, strict=True))
                if self._outside(t.center_w, lo, hi):
                    out.append(f"{at}: the circle about {list(t.center_w)} of radius "
                               f"{t.radius_m} m leaves the geofence {self._box()}")
        if t.surface and t.surface not in self.surfaces:
            out.append(f"{at}.surface {t.surface!r} is not a known surface "
                       f"({', '.join(sorted(self.surfaces)) or 'none configured'})")
        elif (t.kind in ("attach", "detach") or t.tip) and not t.surface:
            out.append(f"{at}.surface: a {'tip' if t.tip else t.kind} task needs a surface")
        if t.speed_mps > self.max_speed:
            out.append(f"{at}.speed_mps {t.speed_mps} is above the envelope's "
                       f"{self.max_speed} m/s (reference.max_speed_mps)")
        if t.arm_q_rad:
            if len(t.arm_q_rad) != len(self.q_min):
                out.append(f"{at}.arm_q_rad: expected {len(self.q_min)} joint angles, got "
                           f"{len(t.arm_q_rad)}")
            else:
                for j, (q, lo, hi) in enumerate(zip(t.arm_q_rad, self.q_min, self.q_max,
                                                    strict=True)):
                    if not lo <= q <= hi:
                        out.append(f"{at}.arm_q_rad[{j}] {q} is outside joint {j + 1}'s limits "
                                   f"[{lo:.4g}, {hi:.4g}] rad (arm.q_min_rad, arm.q_max_rad)")
        for name in ("arm_tip_b_m", "arm_tip_w_m"):
            v = getattr(t, name)
            if v and len(v) != 3:
                out.append(f"{at}.{name}: expected 3 coordinates, got {len(v)}")
        if len(t.arm_tip_w_m) == 3 and self._outside(t.arm_tip_w_m):
            out.append(f"{at}.arm_tip_w_m {list(t.arm_tip_w_m)} is outside the geofence "
                       f"{self._box()}")
        return out

    def check(self, kind: str, payload: bytes | None, header: Header,
              mode: str | None = None, resume_refusal: str | None = None) -> Verdict:
        """`mode`: the mode manager's latest mode, if known (a landing flight takes no mission);
        `resume_refusal`: why the core would refuse a resume now (None: it would take it)."""
        if kind not in KINDS:
            return _no(f"unknown command {kind!r} (known: {', '.join(KINDS)})")
        if payload is not None and len(payload) > self.max_bytes:
            return _no(f"payload of {len(payload)} B is above live.ground.max_command_bytes "
                       f"{self.max_bytes}")
        try:
            body = orjson.loads(payload) if payload else {}
        except orjson.JSONDecodeError as e:
            return _no(f"malformed: not JSON ({e})")
        if not isinstance(body, dict):
            return _no("malformed: the payload must be a JSON object")
        cid = body.pop("id", "")
        if not isinstance(cid, str):
            return _no("malformed: id must be a string")
        reason = body.pop("reason", "")
        if not isinstance(reason, str):
            return _no("malformed: reason must be a string", cid)

        if kind == "estop":
            # an e-stop is never refused by the envelope: only the ACL decides who may send it
            if body:
                return _no(f"unknown key(s) {sorted(body)} (estop takes reason, id)", cid)
            why = f"e-stop from the ground{': ' + reason if reason else ''}"
            return Verdict(True, "e-stop: landing now",
                           ModeRequest(header=header, request="land", reason=why), True, cid)

        if kind == "mode":
            req = body.pop("request", None)
            if body:
                return _no(f"unknown key(s) {sorted(body)} (mode takes request, reason, id)",
                           cid)
            if req not in MODE_REQUESTS:
                return _no(f"request {req!r} is not one of {', '.join(MODE_REQUESTS)}", cid)
            if req == "hold" and mode == modes.LANDING:
                return _no("the vehicle is landing: hold is not possible", cid)
            if req == "resume" and resume_refusal is not None:
                return _no(f"resume: {resume_refusal}", cid)
            return Verdict(True, f"{req} requested",
                           ModeRequest(header=header, request=req,
                                       reason=reason or f"{req} requested from the ground"),
                           command_id=cid)

        tasks = body.pop("tasks", None)
        append = body.pop("append", False)
        if body:
            return _no(f"unknown key(s) {sorted(body)} (mission takes tasks, append, reason, "
                       "id)", cid)
        if not isinstance(append, bool):
            return _no("append must be true or false", cid)
        if not isinstance(tasks, list) or not tasks:
            return _no("tasks must be a non-empty list of mission tasks", cid)
        if len(tasks) > self.max_tasks:
            return _no(f"{len(tasks)} tasks is above live.ground.max_tasks {self.max_tasks}",
                       cid)
        if mode == modes.LANDING:
            return _no("the vehicle is landing: no new mission", cid)
        parsed, problems = [], []
        for i, raw in enumerate(tasks):
            try:
                t = load(Task, raw, f"tasks[{i}]")
            except ConfigError as e:  # unknown keys, wrong types, out of the parameter bounds
                problems.extend(e.problems)
                continue
            problems.extend(self.task_problems(i, t))
            parsed.append(t)
        if problems:
            return _no("; ".join(problems), cid)
        return Verdict(True, f"{len(parsed)} task(s) {'appended' if append else 'queued'}",
                       MissionCommand(header=header, tasks=tuple(map(task_json, parsed)),
                                      append=append, command_id=cid), command_id=cid)
