"""A PX4-like MAVLink 2 endpoint in front of the simulated vehicle, for the HIL dry run.

It is what a companion (ours, or MAVSDK) meets on the wire: sysid 1 / compid 1, a quadrotor
with the PX4 autopilot id; HEARTBEAT with PX4's custom mode (main mode in bits 16-23, sub mode
in 24-31); COMMAND_ACK for arm/disarm, set-mode, set-message-interval, request-message, land;
offboard only with a fresh setpoint stream; the telemetry streams at the requested intervals,
sampled from the simulator's sensor models and converted to NED/FRD; SET_ATTITUDE_TARGET
applied to `sim.fcu.Fcu` (converted back to ENU/FLU) only while in OFFBOARD, as PX4 does; the
offboard-loss failsafe after COM_OF_LOSS_T; PARAM_VALUE from the realism profile; TIMESYNC.

The peer does no timing of its own: the runner calls `poll(now_ns)` to handle what has
arrived and `emit(now_ns, vehicle)` to send what is due, with `now_ns` the simulation time,
which is also this PX4's boot clock. Conversions are written here independently of the
companion's PX4 adapter (from rotation matrices, not its closed forms), so that a frame bug on
either side shows in the contract tests instead of cancelling out.

Outside OFFBOARD (a stand-in for PX4's own position controller): the point and heading the
mode was entered with are held (POSCTL, ALTCTL, AUTO.LOITER; AUTO.LAND descends on it at
MPC_LAND_SPEED) by cascaded position and velocity loops on the plant's state (what EKF2 would
have from the vision it fuses), tilting the thrust for the horizontal part. The offboard-loss
failsafe takes the mode COM_OBL_RC_ACT names (0 Position, 1 Altitude, 5 Hold; anything else
lands). A land detector: descending in AUTO.LAND with the body at most 5 cm above the ground
plane z = 0, landed, and disarmed COM_DISARM_LAND later (the plant has no ground: disarmed, it
stands still). Disarm is accepted in the air, as PX4 does on command. MAV_TYPE GENERIC drops
the thrust, as PX4's `fill_thrust()` does.

Fault injection for the dry run's fault tests: `link_down` cuts the wire both ways (nothing
sent, everything received dropped), a real silence of the UDP peer; `imu_stalled` stops
HIGHRES_IMU alone (PX4's IMU driver stuck while its commander and estimator go on). With
`setpoints` a list, every SET_ATTITUDE_TARGET received is kept there: (now_ns, q ENU/FLU,
thrust, in offboard).
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import struct
import time
from collections import deque

os.environ["MAVLINK20"] = "1"  # for any mavutil user in the process; we use the v2 dialect
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from companion.dynamics.frames import qfrom_rotmat, qnormalize, rotmat, yaw_of  # noqa: E402
from sim.fcu import Fcu  # noqa: E402
from sim.profile import SimProfile  # noqa: E402
from sim.sensors import Imu, Px4Attitude  # noqa: E402
from sim.vehicle import Vehicle  # noqa: E402

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STAB = range(1, 8)
SUB_LOITER, SUB_LAND = 3, 6

# ENU <-> NED and FLU <-> FRD as matrices (both symmetric and their own inverse)
_M_NED_ENU = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
_M_FRD_FLU = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))


def _mm(a, b):
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3))
                 for i in range(3))


def q_ned_frd(q_enu_flu):
    """R_ned_frd = M_ned_enu R_enu_flu M_flu_frd."""
    return qfrom_rotmat(_mm(_mm(_M_NED_ENU, rotmat(q_enu_flu)), _M_FRD_FLU))


def q_enu_flu(q_ned_frd_):
    return qfrom_rotmat(_mm(_mm(_M_NED_ENU, rotmat(qnormalize(q_ned_frd_))), _M_FRD_FLU))


def _param_table(profile: SimProfile, hover: float) -> dict[str, tuple[float, int]]:
    f = profile.fcu
    real, i32 = mav.MAV_PARAM_TYPE_REAL32, mav.MAV_PARAM_TYPE_INT32
    return {
        "MAV_SYS_ID": (1, i32), "MAV_TYPE": (mav.MAV_TYPE_QUADROTOR, i32),
        # PX4's defaults: on offboard loss switch to Position mode (0); land (MPC_LAND_SPEED)
        # and disarm once landed (COM_DISARM_LAND)
        "COM_OF_LOSS_T": (f.offboard_loss_s, real), "COM_OBL_RC_ACT": (0, i32),
        "MPC_LAND_SPEED": (0.7, real), "COM_DISARM_LAND": (2.0, real),
        "EKF2_EV_CTRL": (11, i32), "EKF2_HGT_REF": (3, i32),
        "EKF2_EV_DELAY": (round(profile.mocap.latency_s * 1e3, 3), real),
        "MC_ROLL_P": (f.att_p[0], real), "MC_PITCH_P": (f.att_p[1], real),
        "MC_YAW_P": (f.att_p[2], real), "MC_YAW_WEIGHT": (f.yaw_weight, real),
        "MC_ROLLRATE_P": (f.rate_p[0], real), "MC_ROLLRATE_I": (f.rate_i[0], real),
        "MC_ROLLRATE_D": (f.rate_d[0], real), "MC_PITCHRATE_P": (f.rate_p[1], real),
        "MC_PITCHRATE_I": (f.rate_i[1], real), "MC_PITCHRATE_D": (f.rate_d[1], real),
        "MC_YAWRATE_P": (f.rate_p[2], real), "MC_YAWRATE_I": (f.rate_i[2], real),
        "MC_RR_INT_LIM": (f.rate_int_lim, real), "MC_PR_INT_LIM": (f.rate_int_lim, real),
        "MC_ROLLRATE_MAX": (f.rate_max_dps[0], real), "MC_PITCHRATE_MAX": (f.rate_max_dps[1], real),
        "MC_YAWRATE_MAX": (f.rate_max_dps[2], real),
        "IMU_GYRO_RATEMAX": (round(f.loop_hz), i32), "IMU_GYRO_CUTOFF": (f.gyro_cutoff_hz, real),
        "IMU_DGYRO_CUTOFF": (f.dgyro_cutoff_hz, real), "MPC_THR_HOVER": (hover, real),
    }


def _clamp(x: float, lim: float) -> float:
    return max(-lim, min(lim, x))


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a):
    n = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
    return (a[0] / n, a[1] / n, a[2] / n)


def _param_float(value, ptype: int) -> float:
    """PX4's bytewise encoding: an INT32's bytes go into the float field unchanged."""
    if ptype == mav.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def _param_from_float(value: float, ptype: int):
    if ptype == mav.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<i", struct.pack("<f", value))[0]
    return value


class Px4Peer:
    """url: `udpin:HOST:PORT` (listen, answer the last sender) or `udpout:HOST:PORT`."""

    #: streams we can send, with PX4's default Onboard-mode intervals (us); 0 = off
    DEFAULT_INTERVALS = {
        mav.MAVLINK_MSG_ID_HEARTBEAT: 1_000_000,
        mav.MAVLINK_MSG_ID_HIGHRES_IMU: 20_000,
        mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20_000,
        mav.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,
        mav.MAVLINK_MSG_ID_BATTERY_STATUS: 2_000_000,
        mav.MAVLINK_MSG_ID_SYSTEM_TIME: 1_000_000,
        mav.MAVLINK_MSG_ID_TIMESYNC: 100_000,
        mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1_000_000,
    }

    def __init__(self, url: str, fcu: Fcu, imu: Imu, att: Px4Attitude, profile: SimProfile,
                 hover_thrust: float, params: dict[str, float] | None = None,
                 sysid: int = 1, compid: int = 1, offboard_recent_s: float = 0.5,
                 history: int = 4096):
        self.fcu, self.imu, self.att, self.profile = fcu, imu, att, profile
        self.hover = hover_thrust
        self.sysid, self.compid = sysid, compid
        self.offboard_recent_ns = round(offboard_recent_s * 1e9)
        self.params = _param_table(profile, hover_thrust)
        for k, v in (params or {}).items():
            ptype = self.params.get(k, (0, mav.MAV_PARAM_TYPE_REAL32))[1]
            self.params[k] = (v, ptype)
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        scheme, _, rest = url.partition(":")
        host, _, port = rest.removeprefix("//").rpartition(":")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if scheme == "udpout":
            self.sock.bind(("0.0.0.0", 0))
            self.remote: tuple[str, int] | None = (host, int(port))
        elif scheme in ("udpin", "udp"):
            self.sock.bind((host or "0.0.0.0", int(port)))
            self.remote = None
        else:
            raise ValueError(f"bad URL {url!r}")
        self.fixed_remote = scheme == "udpout"
        # vehicle state, as PX4's commander sees it
        self.armed = False
        self.main_mode, self.sub_mode = MAIN_POSCTL, 0
        self.failsafe = False
        self.failsafe_count = 0
        self.hold_yaw: float | None = None
        self.hold_p: tuple | None = None  # the point a hold mode keeps
        self._landed_ns: int | None = None  # since when the land detector sees the ground
        self._yaw_now: float | None = None  # heading of PX4's attitude estimate, last emit
        self.intervals = dict(self.DEFAULT_INTERVALS)
        self._due: dict[int, int] = {}
        self.last_sp_ns: int | None = None
        self.last_sp: tuple[tuple, float] | None = None  # (q ENU/FLU, thrust)
        self.link_down = False  # test hook: a cut wire, both ways
        self.imu_stalled = False  # test hook: no HIGHRES_IMU (the samples are drawn, not sent)
        self.setpoints: list | None = None  # test record: every setpoint received
        self.client: tuple[int, int] | None = None  # (sysid, compid) of the last commander
        # what was sent and received, for tests comparing the two ends
        self.imu_sent: deque = deque(maxlen=history)  # (time_usec, ImuSample FLU truth)
        self.att_sent: deque = deque(maxlen=history)  # (time_boot_ms, AttitudeSample)
        self.applied: deque = deque(maxlen=history)  # (now_ns, q ENU/FLU, thrust) to the Fcu
        self.odometry: deque = deque(maxlen=history)  # (now_ns, dict)
        self.commands: deque = deque(maxlen=history)  # (command, result)
        self.counts: dict[str, int] = {}  # received, by message name
        self.sent_counts: dict[int, int] = {}  # streamed, by message id
        self.bad_frames = 0
        # TIMESYNC: the client's clock = ours + client_offset_ns (from our requests)
        self._ts_sent: dict[int, None] = {}
        self.client_offset_ns: int | None = None
        self._ts_samples: deque[tuple[int, int]] = deque(maxlen=32)  # (rtt, offset)
        self._unix_minus_boot_ns: int | None = None

    # ------------------------------------------------------------------ I/O
    def close(self) -> None:
        self.sock.close()

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def _send(self, msg) -> None:
        if self.link_down or self.remote is None:
            return
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        # nobody listening yet (ICMP unreachable), a full buffer: lost, like on a radio
        with contextlib.suppress(OSError):
            self.sock.sendto(buf, self.remote)

    def poll(self, now_ns: int) -> int:
        """Handle everything that has arrived; returns the number of messages handled."""
        n = 0
        while True:
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            if self.link_down:
                continue
            msgs = self.mav.parse_buffer(data) or []
            # a datagram holds whole frames: a cut frame must not eat the next datagram
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mav.HEADER_LEN_V1 + 2
            for m in msgs:
                if isinstance(m, mav.MAVLink_bad_data):
                    self.bad_frames += 1
                    continue
                if not self.fixed_remote:
                    self.remote = addr
                t = m.get_type()
                self.counts[t] = self.counts.get(t, 0) + 1
                h = getattr(self, "_on_" + t.lower(), None)
                if h is not None:
                    h(m, now_ns)
                n += 1
        self._check_failsafe(now_ns)
        return n

    # ------------------------------------------------------------------ commander
    def _setpoint_recent(self, now_ns: int) -> bool:
        return self.last_sp_ns is not None and now_ns - self.last_sp_ns <= self.offboard_recent_ns

    def _check_failsafe(self, now_ns: int) -> None:
        if self.main_mode == MAIN_OFFBOARD:
            loss = self.params["COM_OF_LOSS_T"][0]
            if self.last_sp_ns is None or now_ns - self.last_sp_ns > loss * 1e9:
                self.failsafe = True
                self.failsafe_count += 1
                act = int(self.params["COM_OBL_RC_ACT"][0])
                self.main_mode, self.sub_mode = {0: (MAIN_POSCTL, 0), 1: (MAIN_ALTCTL, 0),
                                                 5: (MAIN_AUTO, SUB_LOITER)}.get(
                    act, (MAIN_AUTO, SUB_LAND))
                self._enter_hold()

    def _enter_hold(self) -> None:
        self.hold_yaw = None  # PX4's hold modes keep the heading they were entered with
        self.hold_p = None  # and the point
        self._landed_ns = None

    def _hold(self, now_ns: int, veh: Vehicle) -> None:
        """Not in OFFBOARD: PX4's own position controller holds the point the mode was entered
        at (and its heading), or descends on it at MPC_LAND_SPEED."""
        if self.main_mode == MAIN_OFFBOARD or self._yaw_now is None:
            return
        if self.hold_yaw is None:
            self.hold_yaw = self._yaw_now
        p, v = veh.body_origin_w(), veh.v
        if self.hold_p is None:
            self.hold_p = p
        hp = self.hold_p
        if self.main_mode == MAIN_AUTO and self.sub_mode == SUB_LAND:
            vz_sp = -self.params["MPC_LAND_SPEED"][0]
            if self.armed and p[2] <= 0.05:  # the land detector
                self._landed_ns = self._landed_ns if self._landed_ns is not None else now_ns
                if now_ns - self._landed_ns >= self.params["COM_DISARM_LAND"][0] * 1e9:
                    self.armed = False
        else:
            vz_sp = _clamp(1.5 * (hp[2] - p[2]), 1.0)
        # velocity set points from the position error, accelerations from the velocity error
        a = [_clamp(2.0 * (_clamp(1.0 * (hp[i] - p[i]), 1.0) - v[i]), 3.0) for i in range(2)]
        a.append(_clamp(3.0 * (vz_sp - v[2]), 3.0))
        g = self.profile.vehicle.gravity_mps2
        f = (a[0], a[1], g + a[2])  # per unit mass, along the thrust
        n = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
        z_b = (f[0] / n, f[1] / n, f[2] / n)
        yaw = self.hold_yaw
        x_c = (math.cos(yaw), math.sin(yaw), 0.0)
        y_b = _unit(_cross(z_b, x_c))
        x_b = _cross(y_b, z_b)
        q = qfrom_rotmat(tuple((x_b[i], y_b[i], z_b[i]) for i in range(3)))
        # thrust along z_b for the asked acceleration (its vertical part at least)
        self.fcu.set_setpoint(q, self.hover * n / g, now_ns * 1e-9)

    def _ack(self, m, command: int, result: int) -> None:
        self.commands.append((command, result))
        self._send(mav.MAVLink_command_ack_message(command, result, 0, 0, m.get_srcSystem(),
                                                  m.get_srcComponent()))

    def _for_me(self, m) -> bool:
        return m.target_system in (0, self.sysid) and m.target_component in (0, self.compid)

    def _on_command_long(self, m, now_ns: int) -> None:
        if not self._for_me(m):
            return
        self.client = (m.get_srcSystem(), m.get_srcComponent())
        p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._ack(m, m.command, self._command(m.command, p, now_ns))

    def _on_command_int(self, m, now_ns: int) -> None:
        if not self._for_me(m):
            return
        p = (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z)
        self._ack(m, m.command, self._command(m.command, p, now_ns))

    def _command(self, cmd: int, p: tuple, now_ns: int) -> int:
        A, T, D, U = (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED,
                      mav.MAV_RESULT_DENIED, mav.MAV_RESULT_UNSUPPORTED)
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if self.main_mode == MAIN_OFFBOARD and not self._setpoint_recent(now_ns):
                    return T  # PX4's arming check: offboard without a setpoint stream
                self.armed = True
                self._enter_hold()  # the heading and height at take-off, not at power-on
            else:
                self.armed = False
            return A
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return D
            main, sub = int(p[1]), int(p[2])
            if main == MAIN_OFFBOARD:
                if not self._setpoint_recent(now_ns):
                    return T  # what PX4's commander answers: "no offboard signal"
                self.main_mode, self.sub_mode, self.failsafe = main, 0, False
                q, thrust = self.last_sp
                self.fcu.set_setpoint(q, thrust, self.last_sp_ns * 1e-9)
                return A
            if main in (MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_ACRO, MAIN_STAB) or (
                    main == MAIN_AUTO and sub in (2, 3, 4, 5, 6)):
                self.main_mode, self.sub_mode = main, (sub if main == MAIN_AUTO else 0)
                self._enter_hold()
                return A
            return D
        if cmd == mav.MAV_CMD_NAV_LAND:
            self.main_mode, self.sub_mode = MAIN_AUTO, SUB_LAND
            self._enter_hold()
            return A
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid, interval = int(p[0]), p[1]
            if msgid not in self.DEFAULT_INTERVALS:
                return U
            if interval < 0:
                self.intervals[msgid] = 0
            elif interval == 0:
                self.intervals[msgid] = self.DEFAULT_INTERVALS[msgid]
            else:
                self.intervals[msgid] = max(1000, int(interval))  # PX4 caps streams at 1 kHz
            self._due.pop(msgid, None)
            return A
        if cmd in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msgid = (mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
                     if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES else int(p[0]))
            if msgid == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._send_autopilot_version()
                return A
            if msgid in self.DEFAULT_INTERVALS and msgid not in (
                    mav.MAVLINK_MSG_ID_HIGHRES_IMU, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
                self._due[msgid] = now_ns  # sent at the next emit
                return A
            return U
        return U

    def _on_set_attitude_target(self, m, now_ns: int) -> None:
        if not self._for_me(m):
            return
        mask = m.type_mask
        if mask & mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            return  # PX4 #27627: no thrust, no proof of life
        thrust = m.thrust
        if self.params["MAV_TYPE"][0] == mav.MAV_TYPE_GENERIC:
            thrust = 0.0  # PX4's fill_thrust() has no case for GENERIC
        if mask & mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            q = self.last_sp[0] if self.last_sp else (1.0, 0.0, 0.0, 0.0)  # rates: not modelled
        else:
            q = q_enu_flu(tuple(m.q))
        self.last_sp_ns = now_ns
        self.last_sp = (q, thrust)
        if self.setpoints is not None:
            self.setpoints.append((now_ns, q, thrust, self.main_mode == MAIN_OFFBOARD))
        if self.main_mode == MAIN_OFFBOARD:
            self.fcu.set_setpoint(q, thrust, now_ns * 1e-9)
            self.applied.append((now_ns, q, thrust))

    def _on_timesync(self, m, now_ns: int) -> None:
        if m.tc1 == 0:
            self._send(mav.MAVLink_timesync_message(now_ns, m.ts1))
        elif m.ts1 in self._ts_sent:
            del self._ts_sent[m.ts1]
            rtt = now_ns - m.ts1
            if 0 <= rtt <= 10_000_000:  # the round trip bounds the error by rtt / 2
                self._ts_samples.append((rtt, m.tc1 - (m.ts1 + now_ns) // 2))
                self.client_offset_ns = min(self._ts_samples)[1]

    def _on_param_request_read(self, m, now_ns: int) -> None:
        if not self._for_me(m):
            return
        names = list(self.params)
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
        if m.param_index >= 0:
            if m.param_index < len(names):
                self._send_param(names[m.param_index])
        elif name in self.params:
            self._send_param(name)

    def _on_param_request_list(self, m, now_ns: int) -> None:
        if self._for_me(m):
            for name in self.params:
                self._send_param(name)

    def _on_param_set(self, m, now_ns: int) -> None:
        if not self._for_me(m):
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
        if name in self.params:
            ptype = self.params[name][1]
            self.params[name] = (_param_from_float(m.param_value, ptype), ptype)
            self._send_param(name)

    def _on_odometry(self, m, now_ns: int) -> None:
        q = tuple(m.q)
        if m.frame_id == mav.MAV_FRAME_LOCAL_NED:
            p_w = (m.y, m.x, -m.z)
            q_w = q_enu_flu(q)
        else:  # LOCAL_FRD: our world with y and z negated
            p_w = (m.x, -m.y, -m.z)
            q_w = qfrom_rotmat(_mm(_mm(_M_FRD_FLU, rotmat(qnormalize(q))), _M_FRD_FLU))
        stamp = (None if self.client_offset_ns is None
                 else m.time_usec * 1000 - self.client_offset_ns)
        self.odometry.append((now_ns, {
            "frame_id": m.frame_id, "child_frame_id": m.child_frame_id,
            "estimator_type": m.estimator_type, "p_w": p_w, "q_wb": q_w,
            "time_usec": m.time_usec, "stamp_ns": stamp, "pose_covariance": list(m.pose_covariance),
        }))

    def _on_ping(self, m, now_ns: int) -> None:
        if m.target_system == 0:
            self._send(mav.MAVLink_ping_message(m.time_usec, m.seq, m.get_srcSystem(),
                                                m.get_srcComponent()))

    # ------------------------------------------------------------------ telemetry
    def _send_param(self, name: str) -> None:
        names = list(self.params)
        v, ptype = self.params[name]
        self._send(mav.MAVLink_param_value_message(
            name.encode(), _param_float(v, ptype), ptype, len(names), names.index(name)))

    def _send_autopilot_version(self) -> None:
        caps = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
        self._send(mav.MAVLink_autopilot_version_message(
            caps, 0x010F00FF, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1))

    def custom_mode(self) -> int:
        return (self.main_mode << 16) | (self.sub_mode << 24)

    def emit(self, now_ns: int, vehicle: Vehicle) -> int:
        """Send every stream that is due at `now_ns`; returns the number of frames sent."""
        if self._unix_minus_boot_ns is None:
            self._unix_minus_boot_ns = time.time_ns() - now_ns
        self._yaw_now = yaw_of(self.att.q_est(vehicle))
        if self.armed:
            self._hold(now_ns, vehicle)
        sent = 0
        due = self._due
        for msgid, interval_us in self.intervals.items():
            if interval_us <= 0 and msgid not in due:
                continue
            interval = interval_us * 1000
            t_due = due.get(msgid)
            if t_due is None:
                due[msgid] = now_ns  # first time: now
                t_due = now_ns
            if now_ns < t_due:
                continue
            # next slot on the grid; after a stall restart from now rather than burst
            nxt = t_due + interval
            if interval <= 0:
                del due[msgid]
            else:
                due[msgid] = nxt if nxt > now_ns else now_ns + interval
            self._emit_one(msgid, now_ns, vehicle)
            self.sent_counts[msgid] = self.sent_counts.get(msgid, 0) + 1
            sent += 1
        return sent

    def _emit_one(self, msgid: int, now_ns: int, veh: Vehicle) -> None:
        if msgid == mav.MAVLINK_MSG_ID_HIGHRES_IMU:
            s = self.imu.sample(now_ns, veh)
            if s is None or self.imu_stalled:  # a scripted IMU stall (sim.faults, --fault)
                return
            tu = now_ns // 1000
            self.imu_sent.append((tu, s))
            g, a = s.gyro_b, s.accel_b
            self._send(mav.MAVLink_highres_imu_message(
                tu, a[0], -a[1], -a[2], g[0], -g[1], -g[2], 0.21, 0.0, -0.42, 1013.25, 0.0,
                0.0, 25.0, 0x1FFF & ~0x1C0, 0))
        elif msgid == mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            s = self.att.sample(now_ns, veh)
            ms = now_ns // 1_000_000
            self.att_sent.append((ms, s))
            q = q_ned_frd(s.q_wb)
            w = s.omega_b
            self._send(mav.MAVLink_attitude_quaternion_message(
                ms & 0xFFFFFFFF, q[0], q[1], q[2], q[3], w[0], -w[1], -w[2], [0.0] * 4))
        elif msgid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
            if self.armed:
                base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
            if self.main_mode in (MAIN_OFFBOARD, MAIN_AUTO):
                base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
            state = (mav.MAV_STATE_CRITICAL if self.failsafe and self.armed else
                     mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY)
            self._send(mav.MAVLink_heartbeat_message(
                int(self.params["MAV_TYPE"][0]), mav.MAV_AUTOPILOT_PX4, base, self.custom_mode(),
                state, 3))
        elif msgid == mav.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = 0x3 | 0x20  # 3D gyro, 3D accel, absolute pressure
            self._send(mav.MAVLink_sys_status_message(
                sensors, sensors, sensors, 250, round(self.battery_v(veh) * 1000), -1, -1,
                0, 0, 0, 0, 0, 0))
        elif msgid == mav.MAVLINK_MSG_ID_BATTERY_STATUS:
            cells = [round(self.battery_v(veh) * 1000 / 4)] * 4 + [0xFFFF] * 6
            self._send(mav.MAVLink_battery_status_message(
                0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 2500, cells, -1, -1,
                -1, -1, 0, mav.MAV_BATTERY_CHARGE_STATE_OK, [0] * 4, 0, 0))
        elif msgid == mav.MAVLINK_MSG_ID_SYSTEM_TIME:
            self._send(mav.MAVLink_system_time_message(
                (now_ns + self._unix_minus_boot_ns) // 1000, (now_ns // 1_000_000) & 0xFFFFFFFF))
        elif msgid == mav.MAVLINK_MSG_ID_TIMESYNC:
            self._ts_sent[now_ns] = None
            while len(self._ts_sent) > 32:
                del self._ts_sent[next(iter(self._ts_sent))]
            self._send(mav.MAVLink_timesync_message(0, now_ns))
        elif msgid == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            landed = mav.MAV_LANDED_STATE_IN_AIR if self.armed else mav.MAV_LANDED_STATE_ON_GROUND
            self._send(mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_MC, landed))

    def battery_v(self, veh: Vehicle) -> float:
        """A 4S pack sagging as the plant's thrust does (profile battery_sag_*)."""
        v = self.profile.vehicle
        return 16.4 * (1.0 - v.battery_sag_frac * min(1.0, veh.t_flight / v.battery_sag_time_s))
