"""The sim process: the plant behind the vehicle's MAVLink face (``ruvifist-hil sim``).

Thin by design: the protocol lives in :mod:`ruvifist_hil.mavlink` (sans-IO services behind
:class:`~ruvifist_hil.mavlink.vehicle.Autopilot`); this module owns the sockets, the clock and
the plant, and runs one loop:

1. receive everything readable on every link and hand it to the autopilot (answers go out at
   once, so a mission transfer never waits for the physics);
2. step the physics when due - in real time on the wall clock with the latest command, or in
   lockstep when the step's actuator command has arrived - and publish the new state to the
   controller links (HIL_STATE_QUATERNION, HIL_SENSOR, ODOMETRY);
3. run the timers (heartbeat, mission retries, telemetry streams, failsafe);
4. ``select`` until the next deadline or the next datagram.

Lockstep (``lockstep=True``): the sim publishes the state of step k and integrates k -> k+1
only once a HIL_ACTUATOR_CONTROLS with ``time_usec >= k * dt`` has arrived. Before the first
command it waits (re-publishing the state every FS_TIMEOUT so a late controller gets it). If
commands stop for FS_TIMEOUT it falls back to real time with the thrusters neutral, and
resumes lockstep when they come back. These decisions (hold, publish again, step, real time,
and why) are made by :class:`~ruvifist_hil.simulator.lockstep.Lockstep`, a sans-IO state
machine; this module executes them.
"""
from __future__ import annotations

import json
import math
import logging
import sys
import time
from pathlib import Path
from typing import Callable, Iterable

from pymavlink.dialects.v20 import common as mavlink

import sim
from sim import SimulationDiverged

from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mavlink.link import Link
from ruvifist_hil.mavlink.message import Out, Role, statustext
from ruvifist_hil.mavlink.mission import MissionTimeouts
from ruvifist_hil.mavlink.mission_express import MissionExpress
from ruvifist_hil.mavlink.signing import configure as signing_codec
from ruvifist_hil.mavlink.telemetry import PlantSnapshot
from ruvifist_hil.mavlink.tlog import TLOG_CLOCKS, TlogWriter, sim_stamps, tlog_paths, wall_stamps
from ruvifist_hil.mavlink.transport import LOCKSTEP_SPIN_S, UDP_PEER_TIMEOUT_S, Transport, wait_readable
from ruvifist_hil.mavlink.url import LinkUrl, parse_url
from ruvifist_hil.mavlink.vehicle import Autopilot
from ruvifist_hil.simulator.lockstep import PUBLISH_AGAIN, REAL_TIME, STEP, Lockstep
from ruvifist_hil.signals import StoppableLoop
from ruvifist_hil.waiting import WaitNotice

log = logging.getLogger(__name__)

DEFAULT_GCS = "udpout:127.0.0.1:14550"
#: Real time: if the loop falls further behind than this, drop the backlog instead of racing.
MAX_LAG_S = 0.25


class SimServer(StoppableLoop):
    """Plant + autopilot + links.

    Parameters
    ----------
    gcs : iterable of str or LinkUrl
        Ground-station links (default ``udpout:127.0.0.1:14550``).
    controller : iterable of str or LinkUrl
        Controller links (HIL messages go only there).
    state_dir : Path, optional
        Where mission and parameters persist.
    tlog : Path, optional
        Record the traffic of one link there (both directions), see ``tlog_links``.
    tlog_links : str
        Which links ``tlog`` records (:data:`~ruvifist_hil.mavlink.tlog.TLOG_LINKS`): ``gcs`` the
        first ground-station link (default), ``each`` one file per link, ``hil`` the first
        controller link.
    tlog_clock : str
        ``wall`` (default) or ``sim`` (the wall clock at the start + simulated time) timestamps.
    signing_key : bytes, optional
    lockstep : bool
    plant : sim.Plant, optional
        Default: ``sim.Plant(dt=dt)`` with the shipped vehicle.
    dt : float
        Physics step, s.
    clock : callable
        Monotonic clock, s (injectable for tests).
    udp_peer_timeout_s : float
        A UDP peer silent this long stops receiving telemetry, unless it is its link's last one
        (:class:`~ruvifist_hil.mavlink.transport.UdpPeers`).
    """

    def __init__(self, gcs: Iterable[str | LinkUrl] = (DEFAULT_GCS,), controller: Iterable[str | LinkUrl] = (),
                 state_dir: Path | None = None, tlog: Path | None = None, signing_key: bytes | None = None,
                 lockstep: bool = False, plant=None, dt: float = 0.01,
                 clock: Callable[[], float] = time.monotonic,
                 mission_timeouts: MissionTimeouts = MissionTimeouts(),
                 udp_peer_timeout_s: float = UDP_PEER_TIMEOUT_S,
                 tlog_links: str = "gcs", tlog_clock: str = "wall") -> None:
        urls = [(parse_url(u) if isinstance(u, str) else u, Role.GCS) for u in gcs]
        urls += [(parse_url(u) if isinstance(u, str) else u, Role.CONTROLLER) for u in controller]
        self.plant = plant if plant is not None else sim.Plant(dt=dt)
        _warm_up(self.plant)
        self.dt = float(self.plant.dt)
        self.clock = clock
        self.lockstep = lockstep
        self.autopilot = Autopilot(state_dir, self.dt, self.plant.vehicle.tcm, signing_key, mission_timeouts,
                                   t200=self.plant.vehicle.t200)  # MANUAL_CONTROL maps with the plant's table
        self.autopilot.hil.sim_lockstep = lockstep  # said when a controller connects
        p = self.autopilot.params
        self.plant.set_voltage(p["SIM_VOLTAGE"])
        self.plant.current_ned = (p["SIM_CUR_N"], p["SIM_CUR_E"], p["SIM_CUR_D"])
        self._yaml_bottom_m = self.plant.bottom_depth_m  # SIM_BOTTOM_M = 0 goes back to it
        self._on_bottom = False
        self._set_bottom(p["SIM_BOTTOM_M"])
        p.subscribe(self._on_param)
        self._notices: list[str] = []  # said as STATUSTEXT at the next loop iteration
        #: link index -> its recording; ``tlog`` is the first (the only one unless ``each``)
        self.tlogs = self._open_tlogs(tlog, tlog_links, tlog_clock, [role for _, role in urls]) if tlog else {}
        self.tlog = next(iter(self.tlogs.values()), None)
        self.links: list[Link] = []
        try:
            for i, (url, role) in enumerate(urls):
                try:
                    self.links.append(Link.open(
                        url, i, role, configure_codec=signing_codec(signing_key, i) if signing_key else None,
                        recorder=self.tlogs.get(i), system_id=self.autopilot.system_id,
                        udp_peer_timeout_s=udp_peer_timeout_s))
                except OSError as exc:  # say which link: "udpin:0.0.0.0:14560: Address already in use"
                    text = exc.strerror or str(exc)
                    raise OSError(exc.errno, text if text.startswith(str(url)) else f"{url}: {text}") from None
        except OSError:
            self.close()
            raise
        if signing_key is None:  # (signed links check every write's signature: general path)
            for link in self.links:
                link.express = MissionExpress(self.autopilot.mission, link, self.autopilot.system_id, clock)
        self._controller_links = [link for link in self.links if link.role is Role.CONTROLLER]
        # links that can be unable to send (a TCP server that does not accept): said, not silent
        self._waits = [(link, WaitNotice(log.warning)) for link in self.links
                       if type(link.transport).unreachable is not Transport.unreachable]
        self._next_wait_check = 0.0
        self.has_controller = bool(self._controller_links)
        self.step_index = 0
        self.physics_error: str | None = None
        self._next_step_s = None
        self._lockstep = Lockstep(self.dt, active=lockstep)  # the decisions; the server executes them
        self._published_s = -1e9  # clock of the last state publication
        self.autopilot.snapshot = PlantSnapshot.of(self.plant, 0)

    # ------------------------------------------------------------------ params -> plant
    def _on_param(self, name: str, value: float) -> None:
        p = self.autopilot.params
        if name == "SIM_VOLTAGE":
            self.plant.set_voltage(value)
        elif name.startswith("SIM_CUR_"):
            self.plant.current_ned = (p["SIM_CUR_N"], p["SIM_CUR_E"], p["SIM_CUR_D"])
        elif name == "SIM_BOTTOM_M":
            self._set_bottom(value, say=True)

    def _set_bottom(self, depth_m: float, say: bool = False) -> None:
        """SIM_BOTTOM_M: a flat sea floor this deep, m; 0: the vehicle YAML's (none if it has none).

        A floor put above the hull's lowest corner pushes the vehicle up onto it at once (the
        contact spring, sim/surface.py): said, as the operator would otherwise see a jump."""
        if self.plant.vehicle.hull is None:
            return  # a vehicle without a hull has no corners to touch a floor with
        self.plant.bottom_depth_m = float(depth_m) if depth_m > 0 else self._yaml_bottom_m
        altitude = self.plant.altitude_m
        if say and altitude is not None and altitude < 0.0:
            self._notices.append(
                f"Sea floor moved to {self.plant.bottom_depth_m:.2f} m: above the vehicle (its lowest point "
                f"at {self.plant.bottom_depth_m - altitude:.2f} m), which is pushed up onto it")

    # ------------------------------------------------------------------ I/O
    def describe_links(self) -> list[dict]:
        """URL, role and bound address of every link (ephemeral ports resolved)."""
        out = []
        for link in self.links:
            addr = link.local_address()
            out.append({"url": link.name, "role": link.role.value,
                        "address": list(addr) if addr else None})
        return out

    def send(self, outs: list[Out]) -> None:
        for o in outs:
            try:
                if o.peer is not None:
                    self.links[o.peer.link].send(o.msg, o.peer.key)
                    continue
                for link in self.links:
                    if o.scope.includes(link.role):
                        link.send(o.msg)
            except Exception:  # a message that cannot be packed (a field out of range) is a bug
                log.exception("cannot send %s", o.msg.get_type())  # to log, not a reason to stop

    def receive(self, ready: Iterable[int] | None = None) -> None:
        """Handle everything readable on the links ``select`` reported (all links if None), each
        message answered before the next is read (a mission transfer's per-item messages by the
        links' express path, see ``mission_express``).

        In lockstep it returns as soon as a controller link brought the step's command, so the
        step goes first; the other links are read at the next call, a few µs later. (There is no
        second round: the loop polls for the next message anyway, see ``run_once``.) Links
        without a descriptor to wait on (a serial port being reopened) are always read."""
        hil = self.autopilot.hil
        want = set(ready) if ready is not None else None
        before = hil.received
        for link in self.links:
            fds = link.filenos()
            if want is not None and fds and want.isdisjoint(fds):
                continue
            for peer, msg in link.receive():
                self.send(self._handle(msg, peer))
            if (self.lockstep and link.role is Role.CONTROLLER and hil.received != before
                    and hil.has_command_for(self.step_index)):
                break  # a command arrived in this call: not one already held (that would starve)

    def _handle(self, msg, peer) -> list[Out]:
        """The autopilot's answer; a bug in a service must not take the vehicle down."""
        try:
            return self.autopilot.handle(msg, peer, self.clock())
        except Exception:  # the edge: log, tell the operator, keep serving
            log.exception("error handling %s from %s", msg.get_type(), peer.where)
            return statustext(f"Internal error handling {msg.get_type()}; ignored", 3, peer)

    # ------------------------------------------------------------------ physics
    def _controller_peers(self) -> int:
        return sum(len(link.transport.peers()) for link in self._controller_links)

    def _publish_state(self) -> None:
        self._published_s = self.clock()
        snap = PlantSnapshot.of(self.plant, self.step_index)
        self.autopilot.snapshot = snap
        if self.has_controller:  # ODOMETRY first, on its own: the controller computes meanwhile
            hil = self.autopilot.hil
            odometry = [hil.odometry(snap)]
            for link in self._controller_links:
                link.send_batch(odometry)
            rest = hil.truth_and_sensors(snap)
            if rest:  # (a controller may have turned them off)
                for link in self._controller_links:
                    link.send_batch(rest)

    def step_physics(self, now: float) -> None:
        """Apply the current output and integrate one step, then publish the new state."""
        if self.physics_error is not None:
            return
        self.plant.set_pwm(self.autopilot.output_pwm(now))
        try:
            self.plant.step()
        except SimulationDiverged as exc:  # keep serving every service; the state stays put
            self.physics_error = str(exc)
            self.send(statustext(f"Physics stopped: {exc}. Restart the sim to reset the plant.",
                                 mavlink.MAV_SEVERITY_CRITICAL))
            return
        self.step_index += 1
        if self.plant.bottom_depth_m is not None:
            self._say_bottom_contact()
        self._publish_state()

    def _say_bottom_contact(self) -> None:
        """STATUSTEXT when the hull touches the sea floor or leaves it."""
        on = self.plant.on_bottom
        if on != self._on_bottom:
            self._on_bottom = on
            self.send(statustext(f"Bottom contact at {self.plant.bottom_depth_m:.2f} m" if on else
                                 "Off the bottom", mavlink.MAV_SEVERITY_INFO))

    def _physics(self, now: float) -> None:
        """Execute the lockstep decision (:class:`~ruvifist_hil.simulator.lockstep.Lockstep`),
        or step in real time on the wall clock with the latest command."""
        if self.lockstep and self.has_controller:
            ap = self.autopilot
            hil, st = ap.hil, ap.state
            mode, last_rx_s = st.mode, hil.last_rx_s
            d = self._lockstep.decide(
                now, ap.params["FS_TIMEOUT"], self._published_s, last_rx_s, hil.lockstep_requested,
                hil.received, hil.last_time_usec, self.step_index, st.armed, mode is CustomMode.MANUAL,
                mode is CustomMode.AUTO and ap.mission.mission_state == mavlink.MISSION_STATE_ACTIVE,
                hil.last_mode, self._controller_peers() if last_rx_s is None else 0)
            if d.say is not None:  # the mode changed: said before the step
                self.send(statustext(d.say, d.severity))
            kind = d.kind
            if kind is not REAL_TIME:
                if kind is STEP:
                    self.step_physics(now)
                elif kind is PUBLISH_AGAIN:
                    self._publish_state()
                self._next_step_s = now + self.dt
                return
        if self._next_step_s is None:
            self._next_step_s = now
        if now - self._next_step_s > MAX_LAG_S:
            self._next_step_s = now
        while now >= self._next_step_s:
            self.step_physics(now)
            self._next_step_s += self.dt

    # ------------------------------------------------------------------ loop
    def _open_tlogs(self, path: Path, links: str, clock: str, roles: list[Role]) -> dict[int, TlogWriter]:
        """One writer per recorded link (ValueError for an unknown choice or no such link)."""
        if clock not in TLOG_CLOCKS:
            raise ValueError(f"unknown tlog clock {clock!r}: one of {', '.join(TLOG_CLOCKS)}")
        stamps = sim_stamps(lambda: self.plant.t) if clock == "sim" else wall_stamps(self.clock)
        writers: dict[int, TlogWriter] = {}
        try:
            for i, p in tlog_paths(path, links, roles).items():
                writers[i] = TlogWriter(p, stamps, on_error=lambda why, p=p: self._tlog_failed(why, p))
        except OSError:
            for w in writers.values():
                w.close()
            raise
        return writers

    def _tlog_failed(self, why: str, path: Path | None = None) -> None:
        # (called from inside a send: said from the loop, not from here)
        name = (path or self.tlog.path).name
        self._notices.append(f"Telemetry log stopped: {why}; file {name}, the vehicle keeps running")

    def _say_waits(self, now: float) -> None:
        self._next_wait_check = now + 0.5
        for link, notice in self._waits:
            why = link.transport.unreachable()
            if why is None:
                notice.check(now, None)
                continue
            host_port = link.name.partition(":")[2]
            fix = (f"start the ground station's TCP server first (e.g. `mavproxy.py --master tcpin:{host_port}`), "
                   f"or give a udpout: link, which needs no server" if link.role is Role.GCS
                   else f"is `ruvifist-hil control --connect tcpin:{host_port}` running?")
            notice.check(now, f"{link.name}: {why} - {fix}")

    def run_once(self, max_wait_s: float = 0.05) -> None:
        """One loop iteration (wait at most ``max_wait_s`` for input)."""
        now = self.clock()
        self._physics(now)
        self.send(self.autopilot.poll(now))
        if self._waits and now >= self._next_wait_check:
            self._say_waits(now)
        while self._notices:
            self.send(statustext(self._notices.pop(0), mavlink.MAV_SEVERITY_WARNING))
        deadline = min(self._next_step_s if self._next_step_s is not None else now,
                       self.autopilot.next_deadline())
        wait = max(0.0, min(max_wait_s, deadline - self.clock()))
        fds = [fd for link in self.links for fd in link.filenos()]
        if fds:
            # poll for the answer to what was just sent: the controller's to a lockstep state, a
            # ground station's next mission item or request during a transfer
            since = max(self._published_s if self._lockstep.active and self.has_controller else -math.inf,
                        self.autopilot.mission.last_transfer_s)
            spin = max(0.0, since + LOCKSTEP_SPIN_S - now)
            try:
                ready = wait_readable(fds, wait, spin)
            except (OSError, ValueError):
                ready = fds
        else:
            time.sleep(wait)
            ready = []
        if ready:
            self.receive(ready=ready)
            if self.lockstep:
                self._physics(self.clock())

    def start_banner(self) -> None:
        self.send(statustext("RUVIFIST sim ready"))
        ap = self.autopilot
        for i, text in enumerate(ap.mission.problems + ap.params.problems):  # (also logged)
            self.send(statustext(text, mavlink.MAV_SEVERITY_WARNING, chunk_id=100 + i))

    def starting(self) -> None:
        self._publish_state()
        self.start_banner()

    def close(self) -> None:
        for link in self.links:
            try:
                link.close()
            except OSError:
                pass
        for writer in getattr(self, "tlogs", {}).values():  # (also when __init__ failed midway)
            writer.close()


def _warm_up(plant) -> None:
    """Compile (or load from numba's cache) the plant kernels now, on a scratch plant: a first
    step that compiles for seconds would stall a lockstep controller mid-run."""
    scratch = sim.Plant(plant.vehicle, dt=plant.dt)
    scratch.set_pwm([1500.0] * 8)
    scratch.step()
    scratch.nu_dot, scratch.current_a  # noqa: B018 (the snapshot reads both every step)


#: The lock file in a --state-dir: held (flock) by the sim that uses the directory; it holds its pid.
LOCK_NAME = "sim.lock"


class StateDirInUse(RuntimeError):
    """Another sim holds the state directory's lock; the message names the directory and its pid."""


def lock_state_dir(state_dir: Path):
    """Lock ``state_dir`` for this process's life (``fcntl.flock`` on its :data:`LOCK_NAME`,
    released when the returned file is closed or the process ends, ``kill -9`` too): two sims
    writing one mission.json / params.json / fence.json would overwrite each other's changes.

    Raises
    ------
    StateDirInUse
        Another process holds it.
    OSError
        The directory or the lock file cannot be created.
    """
    import fcntl
    import os

    state_dir = Path(state_dir)
    state_dir.mkdir(parents=True, exist_ok=True)
    f = open(state_dir / LOCK_NAME, "a+", encoding="ascii")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        pid = f.read().strip() or "unknown (it is starting)"
        f.close()
        raise StateDirInUse(f"{state_dir} is in use by another sim (pid {pid}): two sims would overwrite "
                            "each other's mission, fence and parameters; stop it, or give this one its "
                            "own --state-dir") from None
    except OSError:
        f.close()
        raise
    f.truncate(0)
    f.write(f"{os.getpid()}\n")
    f.flush()
    return f


def print_ready(server: SimServer, stream=sys.stdout) -> None:
    """One JSON line announcing the links (tests and scripts read the ephemeral ports from it)."""
    stream.write(json.dumps({"ready": True, "links": server.describe_links()}) + "\n")
    stream.flush()


__all__ = ["SimServer", "DEFAULT_GCS", "StateDirInUse", "lock_state_dir", "print_ready"]
