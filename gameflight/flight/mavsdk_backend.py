"""``gameflight fly --backend mavsdk``: the same flight through MAVSDK 4.x's plugins.

The session (:class:`gameflight.flight.session.Session`) and the loop
(:func:`gameflight.flight.loop.run_flight`) are the pymavlink backend's; only the
link differs. :class:`MavsdkLink` runs MAVSDK's asyncio API (``mavsdk.asyncio``,
embedded core, no ``mavsdk_server``) on an event loop in a background thread:

- setpoints: ``OffboardAsync.set_attitude_rate(AttitudeRate(roll_deg_s,
  pitch_deg_s, yaw_deg_s, thrust_value))``, body FRD deg/s (converted from the
  shaper's FRD rad/s) and normalised thrust. MAVSDK sends SET_ATTITUDE_TARGET
  with type_mask 128 at once and re-sends the last one at 20 Hz by itself.
- commands: arm ``ActionAsync.arm()``, offboard ``OffboardAsync.start()``
  (MAVSDK refuses it before a setpoint was set), Hold ``ActionAsync.hold()``,
  Land ``ActionAsync.land()``, the disarm on the ground ``ActionAsync.disarm()``.
  A plugin call that returns is an ACCEPTED ACK for the session; a failed ``start()``
  counts as TEMPORARILY_REJECTED (the session retries), any other failure as DENIED.
- telemetry: rates asked with ``TelemetryAsync.set_rate_position_velocity_ned``
  and ``set_rate_attitude_quaternion`` (or ``set_rate_odometry``); the messages
  themselves (HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE_QUATERNION, ODOMETRY) come
  raw through ``MavlinkDirectAsync.subscribe_message`` so the same
  :class:`~gameflight.pose.mavlink.MavlinkPoseSource` and heartbeat logic apply.
  Each is stamped with ``time.monotonic()`` when MAVSDK's callback fires.
- parameters (the dialect's hover thrust, PX4: MPC_THR_HOVER; the offboard-loss time fly sets for the flight):
  ``ParamAsync.get_param_float`` / ``set_param_float`` (``_int`` for INT32 parameters).
- the watch (issue 11): COMMAND_ACKs come raw too; one addressed to someone else is counted
  (``foreign_acks``), one addressed to MAVSDK's ids (1, 195) for a command neither fly nor MAVSDK's own
  machinery (:data:`MAVSDK_OWN_COMMANDS`) sent ends the flight as another controller's; the armed flag and
  mode of every heartbeat are the session's, as on the pymavlink backend.
- the gate (issue 22 item 3): MAVSDK never holds the vehicle's link itself. gameflight opens it as the
  pymavlink backend does (:class:`~gameflight.link.connection.MavConnection`: a ``udpin`` port bound
  exclusively, so a second flyer on it is refused, exit 3; locked to the autopilot's address once its
  heartbeat is heard, so nothing goes to anyone else and datagrams from elsewhere are dropped unparsed),
  takes as the target the autopilot that answers a parameter read
  (:meth:`~gameflight.flight.autopilot.AutopilotLink.wait_heartbeat`: a heartbeat from system 42 heard
  first is not taken), and only then starts MAVSDK on a private loopback port behind it. A thread relays:
  the target system's frames to MAVSDK (nothing from any other system: MAVSDK discovers that one vehicle),
  MAVSDK's frames to the locked vehicle only.
- target: the (system, component) that answered; the set-up then asks the dialect.
- pose forwarding (``forward_odometry_hz``) is not offered: MAVSDK's Mocap
  plugin sends ODOMETRY with its own frame spelling (MOCAP_NED or LOCAL_FRD),
  not the LOCAL_NED / BODY_FRD / VISION message the pymavlink backend sends,
  so the set-up (:mod:`gameflight.services.fly`) refuses the option (exit 2).
- tlog: MAVSDK gets a second connection, ``udpout`` to a local tap socket with
  forwarding on: everything it receives from the vehicle, and its own broadcast
  messages (HEARTBEAT, PING), arrive there and are written to the tlog as
  received. MAVSDK routes targeted messages only to the vehicle's connection,
  so the SET_ATTITUDE_TARGET and COMMAND_LONG it sends for us never reach the
  tap: those are written as re-encoded copies of what was handed to MAVSDK
  (type_mask 128, q zeros as MAVSDK sends, rates in rad/s; the command with
  its params), from MAVSDK's own ids. They are the content, not MAVSDK's bytes.
- MAVSDK's own log (``[Info ]``, ``[Debug]`` lines) never reaches the terminal: it is
  taken through ``mavsdk.log_subscribe`` and written to ``mavsdk.log`` in the flight's
  folder once an autopilot was found (a failed connect is reported by its error alone).
"""

from __future__ import annotations

import asyncio
import json
import math
import queue
import select
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import deque

from gameflight.errors import LinkError
from gameflight.flight.autopilot import TELEMETRY_MESSAGES, AutopilotLink
from gameflight.flight.failsafe import Setpoint
from gameflight.link import px4
from gameflight.link.connection import MavConnection, ack_addressed_to, parse_url
from gameflight.link.dialect import CommandResult
from gameflight.link.logfile import LogSink, create_log

__all__ = ["MavsdkLink", "mavsdk_url", "MAVSDK_OWN_COMMANDS", "MAVSDK_LOG_LINES"]

#: commands MAVSDK's plugins and core send by themselves (message rates, requests for messages and capabilities,
#: the mode and arming of the plugins fly calls): an ACK for one of these is MAVSDK's business, not an intruder's
MAVSDK_OWN_COMMANDS = frozenset({176, 400, 511, 512, 519, 520, 521, 2504, 2505})

#: MAVSDK's own log lines kept for ``mavsdk.log`` (the oldest dropped beyond this many)
MAVSDK_LOG_LINES = 20_000


class _MavsdkLogRouter:
    """MAVSDK's own log (``[04:56:14|Info ] MAVSDK version ...``) kept off the terminal.

    MAVSDK logs through one process-wide callback (``mavsdk.log_subscribe``), called on its own
    threads; subscribed once, it hands each line to the open :class:`MavsdkLink` (which writes them
    to ``mavsdk.log`` in the flight's folder) and drops it when none is open. Returning True stops
    MAVSDK's default printing.
    """

    def __init__(self):
        self.sink = None  #: a collections.deque of lines, or None
        self._subscribed = False
        self._lock = threading.Lock()

    def attach(self, sink) -> None:
        with self._lock:
            if not self._subscribed:
                from mavsdk import log_subscribe

                log_subscribe(self._on_line)
                self._subscribed = True
            self.sink = sink

    def detach(self, sink) -> None:
        with self._lock:
            if self.sink is sink:
                self.sink = None

    def _on_line(self, level, message: str, file, line: int) -> bool:
        sink = self.sink
        if sink is not None:
            where = f" ({file}:{line})" if file else ""
            sink.append(f"{time.strftime('%H:%M:%S')} {getattr(level, 'name', level)} {message}{where}")
        return True


_LOG_ROUTER = _MavsdkLogRouter()


def mavsdk_url(url: str) -> str:
    """A pymavlink-style URL in MAVSDK's spelling: ``udpin:H:P`` -> ``udpin://H:P``, serial -> ``serial://DEV:BAUD``."""
    ep = parse_url(url)
    if ep.scheme == "serial":
        return f"serial://{ep.device}:{ep.baud}"
    scheme = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpin": "tcpin"}[ep.scheme]
    return f"{scheme}://{ep.host}:{ep.port}"


class _Msg:
    """A MAVLink message decoded from MAVSDK's JSON, with the pymavlink accessors the flyer uses."""

    def __init__(self, raw):
        self.__dict__.update(json.loads(raw.fields_json))
        self._type = raw.message_name
        self._src = (int(raw.system_id), int(raw.component_id))

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:
        return self._src[0]

    def get_srcComponent(self) -> int:
        return self._src[1]


class _Gate:
    """The vehicle's link held by gameflight, MAVSDK behind it on a private loopback socket (module docstring).

    ``conn`` is the vehicle's :class:`MavConnection` (locked, its target chosen). On UDP a relay process
    (:mod:`gameflight.link.gate`, the sockets inherited) moves the target system's frames to MAVSDK (the first
    address that writes to :attr:`port`) and MAVSDK's frames to the vehicle's address only, unparsed; a thread
    in fly would contend for the interpreter lock with the 200 Hz loop. Other links (serial, TCP) are parsed by
    a thread here.
    """

    def __init__(self, conn: MavConnection, system: int):
        self.conn, self.system = conn, int(system)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mavsdk_addr: tuple[str, int] | None = None
        self._proc = None
        self._thread = None
        self._stop = threading.Event()
        route = conn.udp_route()
        if route is not None:
            vsock, peer = route
            host, port = socket.getaddrinfo(peer[0], peer[1], socket.AF_INET, socket.SOCK_DGRAM)[0][4]
            strict = "1" if conn.endpoint.scheme == "udpin" else "0"
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "gameflight.link.gate", str(vsock.fileno()), str(self.sock.fileno())]
                + [host, str(port), str(self.system), strict],
                pass_fds=(vsock.fileno(), self.sock.fileno()),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        else:
            self.sock.setblocking(False)
            self._thread = threading.Thread(target=self._run, name="mavsdk-gate", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        """A stream link (serial, TCP): parsed here, the target system's messages to MAVSDK."""
        fds = [self.sock] + ([self.conn.fileno()] if self.conn.fileno() is not None else [])
        while not self._stop.is_set():
            try:
                select.select(fds, [], [], 0.02)
                for m in self.conn.drain(2000):
                    buf = m.get_msgbuf()
                    if m.get_srcSystem() == self.system and buf and self.mavsdk_addr is not None:
                        self.sock.sendto(bytes(buf), self.mavsdk_addr)
                for _ in range(2000):
                    try:
                        data, addr = self.sock.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    if self.mavsdk_addr is None:
                        self.mavsdk_addr = addr  # MAVSDK's udpout sends its heartbeat first
                    if addr == self.mavsdk_addr:
                        self.conn.send_raw(data)
            except (OSError, LinkError):
                if self._stop.is_set():
                    return
                time.sleep(0.02)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._proc is not None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self.sock.close()


class MavsdkLink:
    """The link interface of :func:`run_flight` over MAVSDK (see the module docstring)."""

    #: appended to the set-up messages that name the autopilot
    tag = " (MAVSDK)"

    def __init__(
        self,
        url: str,
        *,
        tlog_path=None,
        mavlink_pose=None,
        connect_timeout_s: float = 10.0,
        clock=time.monotonic,
        mavsdk_log_path=None,
    ):
        self.url = mavsdk_url(url)
        #: the vehicle's link, held by gameflight (the gate): bound first, a second flyer on the port is refused
        self._vehicle = MavConnection(url, lock_peer=parse_url(url).scheme == "udpin")
        #: MAVSDK's own log lines (never printed); written to ``mavsdk_log_path`` at close once an autopilot was found
        self.mavsdk_log: deque[str] = deque(maxlen=MAVSDK_LOG_LINES)
        self.mavsdk_log_path = mavsdk_log_path
        self.system = None
        self.clock = clock
        self.mavlink_pose = mavlink_pose
        self.events = None
        self.target: tuple[int, int] | None = None  #: the autopilot's ids, from its first heartbeat
        self.last_heartbeat = None
        self.sent = 0
        self.received = 0
        self.failed_setpoints = 0
        self.forwarded = 0
        self.foreign_acks = 0  #: COMMAND_ACKs from the autopilot addressed to someone else (ignored)
        self.commands_sent: set[int] = set()  #: MAV_CMD ids fly asked MAVSDK to send
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._rx, self._tx = socket.socketpair()
        self._rx.setblocking(False)
        self._tx.setblocking(False)
        self._inflight: set[str] = set()
        self._tasks: list = []
        self._tap = MavConnection("udpin:127.0.0.1:0")
        self._gate: _Gate | None = None
        self._tlog = (
            LogSink(create_log(tlog_path, binary=True, replace=True), f"the telemetry log {tlog_path}")
            if tlog_path is not None
            else None
        )
        self._tlog_flushed = clock()
        #: MAVSDK's own ids as a companion computer: what its messages carry, and what the ACKs for them address
        self.own_ids = (1, 195)
        self._enc = self._tap.mavlink.MAVLink(None, srcSystem=self.own_ids[0], srcComponent=self.own_ids[1])
        self._t_boot = clock()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="mavsdk", daemon=True)
        _LOG_ROUTER.attach(self.mavsdk_log)  # before MAVSDK starts: its first line is its version
        try:
            deadline = time.monotonic() + connect_timeout_s
            self._open_gate(connect_timeout_s)  # answered target, peer lock, the relay to MAVSDK
            self._thread.start()
            remaining = max(1.0, deadline - time.monotonic() + 2.0)  # the vehicle answered: MAVSDK sees it next
            self._run(self._connect(remaining), remaining + 5.0)
        except BaseException:
            self.close()
            raise

    def _open_gate(self, timeout_s: float) -> None:
        """On the vehicle's link (opened as the pymavlink backend opens it): its answered target, then the relay
        to MAVSDK."""
        conn = self._vehicle
        probe = AutopilotLink(conn)
        try:
            hb = probe.wait_heartbeat(timeout_s, announce=True)  # LinkError naming what was heard if none answers
        finally:
            conn.listeners.remove(probe._dispatch)
        self.target = probe.target
        self.last_heartbeat = (self.clock(), hb)  # the answered autopilot's heartbeat (pymavlink's message)
        self._gate = _Gate(conn, self.target[0])

    # ------------------------------------------------------------------ event-loop plumbing
    def _run(self, coro, timeout: float):
        fut = asyncio.run_coroutine_threadsafe(coro, self._loop)
        try:
            return fut.result(timeout)
        except TimeoutError:
            fut.cancel()
            raise LinkError(f"MAVSDK did not answer within {timeout:g} s") from None

    async def _connect(self, timeout_s: float):
        from mavsdk.asyncio import ComponentType, Configuration, ForwardingOption, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self._md = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        await self._md.__aenter__()
        try:
            await self._md.add_any_connection(f"udpout://127.0.0.1:{self._gate.port}", ForwardingOption.ON)
            await self._md.add_any_connection(f"udpout://127.0.0.1:{self._tap.local_port}", ForwardingOption.ON)
        except Exception as exc:
            raise LinkError(f"MAVSDK cannot open {self.url}: {exc}") from None
        system = await self._md.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise LinkError(f"the autopilot answered on {self.url} but MAVSDK did not see it within {timeout_s:g} s")
        self.system = system
        self._attitude_rate = AttitudeRate  # the setpoint type, kept for the loop (no import per period)
        self.offboard = OffboardAsync(system)
        self.action = ActionAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.param = ParamAsync(system)
        self.direct = MavlinkDirectAsync(system)
        kinds = ["HEARTBEAT", "COMMAND_ACK"]
        kinds += list(self.mavlink_pose.message_types()) if self.mavlink_pose is not None else []
        for kind in kinds:
            self._tasks.append(asyncio.ensure_future(self._subscribe(kind)))

    async def _subscribe(self, kind: str):
        async for raw in self.direct.subscribe_message(kind):
            self._queue.put(("msg", self.clock(), raw))
            try:
                self._tx.send(b"\x01")
            except OSError:
                pass

    # ------------------------------------------------------------------ the link interface
    def attach(self, events) -> None:
        self.events = events
        if self.last_heartbeat is not None:
            t, hb = self.last_heartbeat
            events.on_heartbeat(t, hb.base_mode, hb.custom_mode)

    def fileno(self) -> int:
        return self._rx.fileno()

    def _write_tlog(self, buf: bytes) -> None:
        if self._tlog is None:
            return
        self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(buf))
        now = self.clock()
        if now - self._tlog_flushed >= 1.0:
            self._tlog.flush()
            self._tlog_flushed = now

    def _write_sent(self, msg) -> None:
        if self._tlog is not None:
            self._write_tlog(msg.pack(self._enc))

    def poll(self) -> None:
        for m in self._tap.drain():
            self._write_tlog(m.get_msgbuf())
        try:
            while self._rx.recv(4096):
                pass
        except (BlockingIOError, InterruptedError, OSError):
            pass
        while True:
            try:
                kind, t, item = self._queue.get_nowait()
            except queue.Empty:
                return
            if kind == "ack":
                if self.events is not None:
                    self.events.on_ack(t, item[0], item[1])
                continue
            self.received += 1
            msg = _Msg(item)
            if msg.get_type() == "HEARTBEAT":
                src = (msg.get_srcSystem(), msg.get_srcComponent())
                if src == self.target:  # the autopilot that answered (the gate's probe), nobody else
                    self.last_heartbeat = (t, msg)
                    if self.events is not None:
                        self.events.on_heartbeat(t, msg.base_mode, msg.custom_mode)
            elif msg.get_type() == "COMMAND_ACK":
                self._watch_ack(t, msg)
            elif self.mavlink_pose is not None and self.target is not None and msg.get_srcSystem() == self.target[0]:
                self.mavlink_pose.feed(msg, t)

    def _watch_ack(self, t: float, msg) -> None:
        """The autopilot's COMMAND_ACKs, as MAVSDK heard them (its plugins match their own): one addressed to
        someone else is counted (another ground station's answer); one addressed to MAVSDK's ids for a command
        neither fly nor MAVSDK's own machinery sent is an intruder commanding the vehicle with our ids."""
        if self.target is None or msg.get_srcSystem() != self.target[0]:
            return
        if not ack_addressed_to(msg, self.own_ids):
            self.foreign_acks += 1
            return
        command = int(getattr(msg, "command", -1))
        if command in self.commands_sent or command in MAVSDK_OWN_COMMANDS:
            return
        if self.events is not None and hasattr(self.events, "on_intruder"):
            self.events.on_intruder(
                t, f"a COMMAND_ACK for command {command} fly never sent, addressed to fly: another controller"
            )

    def wait_heartbeat(self, timeout_s: float):
        deadline = self.clock() + timeout_s
        while self.last_heartbeat is None and self.clock() < deadline:
            self.poll()
            time.sleep(0.01)
        if self.last_heartbeat is None:
            raise LinkError(f"no autopilot heartbeat on {self.url} within {timeout_s:g} s")
        return self.last_heartbeat[1]

    def send_setpoint(self, sp: Setpoint, target=None) -> None:
        if not sp.is_finite():
            raise ValueError("refusing to send a non-finite setpoint")
        roll, pitch, yaw = sp.deg_s
        fut = asyncio.run_coroutine_threadsafe(
            self.offboard.set_attitude_rate(self._attitude_rate(roll, pitch, yaw, float(sp.thrust_norm))), self._loop
        )
        fut.add_done_callback(self._count_setpoint)
        ms = int((self.clock() - self._t_boot) * 1e3) & 0xFFFFFFFF
        w = sp.omega_frd
        self._write_sent(
            self._enc.set_attitude_target_encode(
                ms,
                self.target[0],
                self.target[1],
                px4.TYPE_MASK_BODY_RATES_THRUST,
                [0.0] * 4,
                float(w[0]),
                float(w[1]),
                float(w[2]),
                float(sp.thrust_norm),
            )
        )

    def _count_setpoint(self, fut) -> None:
        if fut.cancelled() or fut.exception() is not None:
            self.failed_setpoints += 1
        else:
            self.sent += 1

    def send_command(self, request, target=None) -> None:
        if request.name in self._inflight:  # MAVSDK retries on its own; one call per command at a time
            return
        calls = {
            "arm": self.action.arm,
            "offboard": self.offboard.start,
            "hold": self.action.hold,
            "land": self.action.land,
            "disarm": self.action.disarm,  # what fly armed, when the flight ends before its switch
        }
        call = calls[request.name]
        self._inflight.add(request.name)
        self.commands_sent.add(int(request.command))
        p = [float(x) for x in request.params] + [0.0] * (7 - len(request.params))
        self._write_sent(self._enc.command_long_encode(self.target[0], self.target[1], request.command, 0, *p))

        async def run():
            try:
                await call()
                result = CommandResult.ACCEPTED
            except Exception:
                result = CommandResult.TEMPORARILY_REJECTED if request.name == "offboard" else CommandResult.DENIED
            finally:
                self._inflight.discard(request.name)
            self._queue.put(("ack", self.clock(), (request.command, result)))
            try:
                self._tx.send(b"\x01")
            except OSError:
                pass

        asyncio.run_coroutine_threadsafe(run(), self._loop)

    def send_heartbeat(self) -> None:
        pass  # MAVSDK sends our HEARTBEAT at 1 Hz itself

    def forward_pose(self, pose, rate_hz: float) -> None:
        pass  # not offered on this backend: the set-up refuses forward_odometry_hz (module docstring)

    def request_telemetry(self, mode: str, rate_hz: float, timeout_s: float = 0.5, retries: int = 3) -> list[str]:
        """Ask MAVSDK's Telemetry plugin for the pose messages of ``mode`` at ``rate_hz``.

        As on the pymavlink link, not essential: a refusal is returned as a warning.
        """

        async def go():
            if mode == "odometry":
                await self.telemetry.set_rate_odometry(rate_hz)
            else:
                await self.telemetry.set_rate_position_velocity_ned(rate_hz)
                await self.telemetry.set_rate_attitude_quaternion(rate_hz)

        try:
            self._run(go(), 5.0)
        except Exception as exc:
            ids = ", ".join(str(i) for i in TELEMETRY_MESSAGES[mode])
            return [f"telemetry rate for message {ids} not set ({exc}); flying at the autopilot's rate"]
        return []

    def set_param(self, name: str, value: float, param_type: int, timeout_s: float = 1.0, retries: int = 3) -> float:
        """``ParamAsync.set_param_float`` / ``set_param_int`` by the MAV_PARAM_TYPE (6 INT32, 9 REAL32); the value
        read back, or :class:`LinkError` (the caller checks it)."""

        async def go():
            if param_type == 6:
                await self.param.set_param_int(name, int(round(value)))
                return float(await self.param.get_param_int(name))
            await self.param.set_param_float(name, float(value))
            return float(await self.param.get_param_float(name))

        try:
            return float(self._run(go(), timeout_s * retries + 2.0))
        except LinkError:
            raise
        except Exception as exc:
            raise LinkError(f"the autopilot did not take {name} = {value:g} through MAVSDK: {exc}") from None

    def read_param(self, name: str, timeout_s: float = 1.0, retries: int = 3) -> float:
        async def go():
            return await self.param.get_param_float(name)

        try:
            value = float(self._run(go(), timeout_s * retries + 2.0))
        except LinkError:
            raise
        except Exception as exc:
            raise LinkError(f"the autopilot did not give {name} through MAVSDK: {exc}") from None
        if not math.isfinite(value):
            raise LinkError(f"the autopilot reported {name} = {value}")
        return value

    @property
    def tlog_errors(self) -> int:
        """tlog writes that failed (a full disk): the tlog stopped at the first, the flight did not."""
        return self._tlog.errors if self._tlog is not None else 0

    def stats_dict(self) -> dict:
        return {
            "sent": self.sent,
            "received": self.received,
            "bad": self.failed_setpoints,
            "forwarded": self.forwarded,
            "foreign_acks": self.foreign_acks,
        }

    def close(self) -> None:
        async def shutdown():
            for task in self._tasks:
                task.cancel()
            md = getattr(self, "_md", None)
            if md is not None:
                await md.__aexit__(None, None, None)

        if self._gate is not None:
            self._gate.close()
        if self._loop.is_running():
            try:
                asyncio.run_coroutine_threadsafe(shutdown(), self._loop).result(5.0)
            except Exception:
                pass
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5.0)
        try:
            self._tap.drain()
        except Exception:
            pass
        self._tap.close()
        self._vehicle.close()
        if self._tlog is not None:
            self._tlog.close()
        self._rx.close()
        self._tx.close()
        _LOG_ROUTER.detach(self.mavsdk_log)
        self._write_mavsdk_log()

    def _write_mavsdk_log(self) -> None:
        """MAVSDK's lines to ``mavsdk.log``, when an autopilot was found (a failed connect leaves no file)."""
        if self.mavsdk_log_path is None or self.system is None or not self.mavsdk_log:
            return
        try:
            with create_log(self.mavsdk_log_path, replace=True) as fh:
                fh.write("\n".join(self.mavsdk_log) + "\n")
        except (OSError, ValueError):
            pass  # the flight is over; its own logs stand
