"""Lockstep decisions with injected time: no sockets, no sleeping, no server.

The rig plays the server: it passes the facts of the moment to :meth:`Lockstep.decide` and does
what the decision says (a step integrates and publishes the next state, publishing again stamps
the publication), and the tests play the controller and the vehicle.
"""
from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.hil import time_usec_of_step
from ruvifist_hil.simulator import lockstep as ls
from ruvifist_hil.simulator.lockstep import (
    INCONSISTENT_TEXT, LOCKSTEP_RESEND_S, RESUMED_TEXT, SILENT_TEXT, STALE_FALLBACK_S, STALE_REPEAT_S,
    Decision, Kind, Lockstep, Reason, hold_reason)

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
AUTO = mavlink.MAV_MODE_FLAG_AUTO_ENABLED
DT = 0.01
T0 = 100.0  # the fake clock's start (a monotonic clock is far from 0)
FS = 0.5  # FS_TIMEOUT (the parameter's default)


class Rig:
    """The server around a :class:`Lockstep`, on a fake clock."""

    def __init__(self, timeout: float = FS, armed: bool = True, executing: bool = False) -> None:
        self.lock = Lockstep(DT)
        self.now = T0
        self.timeout = timeout
        self.published_s = -1e9
        self.step = 0
        self.log: list[Decision] = []
        # the controller's last command (HIL_ACTUATOR_CONTROLS)
        self.received = 0
        self.last_rx_s: float | None = None
        self.command_usec: int | None = None
        self.command_mode = 0
        self.requested = True
        self.peers = 0
        # the vehicle
        self.armed, self.manual, self.executing = armed, False, executing

    def command(self, mode: int = ARMED, usec: int | None = None, lockstep: bool = True) -> None:
        """The controller answers the published step now (``usec``: another time_usec)."""
        self.received += 1
        self.last_rx_s = self.now
        self.command_usec = time_usec_of_step(self.step, DT) if usec is None else usec
        self.command_mode = mode
        self.requested = lockstep

    def at(self, t: float) -> Decision:
        """The server's loop at ``T0 + t``: the decision, executed."""
        assert T0 + t >= self.now, "the clock is monotonic"
        self.now = T0 + t
        d = self.lock.decide(self.now, self.timeout, self.published_s, self.last_rx_s, self.requested,
                             self.received, self.command_usec, self.step, self.armed, self.manual,
                             self.executing, self.command_mode, self.peers)
        if d.kind is Kind.STEP or d.kind is Kind.REAL_TIME:  # (real time: one wall-clock step)
            self.step += 1
            self.published_s = self.now
        elif d.kind is Kind.PUBLISH_AGAIN:
            self.published_s = self.now
        self.log.append(d)
        return d

    def answered(self, t: float, mode: int = ARMED) -> Decision:
        """The controller's command for the published step arrives at ``T0 + t``."""
        self.now = T0 + t
        self.command(mode)
        return self.at(t)


def is_(d: Decision, kind: Kind, reason: Reason, say: str | None = None) -> bool:
    return (d.kind, d.reason, d.say) == (kind, reason, say)


def running(timeout: float = FS, **vehicle) -> Rig:
    """A rig past the first command: step 0 answered and taken, step 1 published at T0."""
    r = Rig(timeout, **vehicle)
    r.command(ARMED | (AUTO if r.executing else 0))
    assert is_(r.at(0.0), Kind.STEP, Reason.COMMAND)
    return r


# ---------------------------------------------------------------------- before the first command
def test_before_the_first_command_step_0_is_held_and_republished_every_fs_timeout():
    r = Rig()
    assert is_(r.at(0.0), Kind.PUBLISH_AGAIN, Reason.WAITING_FOR_CONTROLLER)
    assert is_(r.at(0.01), Kind.HOLD, Reason.WAITING_FOR_CONTROLLER)
    assert is_(r.at(0.49), Kind.HOLD, Reason.WAITING_FOR_CONTROLLER)
    assert is_(r.at(0.5), Kind.PUBLISH_AGAIN, Reason.WAITING_FOR_CONTROLLER)  # FS_TIMEOUT later
    assert is_(r.at(0.99), Kind.HOLD, Reason.WAITING_FOR_CONTROLLER)
    assert is_(r.at(1.0), Kind.PUBLISH_AGAIN, Reason.WAITING_FOR_CONTROLLER)
    assert r.step == 0 and r.lock.active and all(d.say is None for d in r.log)


def test_a_new_controller_peer_gets_the_held_state_at_once():
    r = Rig()
    r.at(0.0)
    r.peers = 1  # a controller's first datagram (a HEARTBEAT): its address is known
    assert is_(r.at(0.1), Kind.PUBLISH_AGAIN, Reason.NEW_CONTROLLER_PEER)
    assert is_(r.at(0.2), Kind.HOLD, Reason.WAITING_FOR_CONTROLLER)  # once per newcomer
    r.peers = 2
    assert is_(r.at(0.3), Kind.PUBLISH_AGAIN, Reason.NEW_CONTROLLER_PEER)
    # the period restarts at the last publication
    assert is_(r.at(0.79), Kind.HOLD, Reason.WAITING_FOR_CONTROLLER)
    assert is_(r.at(0.8), Kind.PUBLISH_AGAIN, Reason.WAITING_FOR_CONTROLLER)


def test_the_first_command_releases_step_0():
    r = Rig()
    r.at(0.0)
    assert is_(r.answered(0.02), Kind.STEP, Reason.COMMAND)
    assert r.step == 1


# ---------------------------------------------------------------------- one step per command
def test_exactly_one_step_per_command_even_for_a_far_future_time():
    r = running(timeout=5.0)
    r.command(usec=2**63)  # "for" every step to come
    assert is_(r.at(0.001), Kind.STEP, Reason.COMMAND)
    assert is_(r.at(0.002), Kind.HOLD, Reason.WAITING_FOR_COMMAND)  # the same command: no second step
    assert r.step == 2
    assert is_(r.answered(0.003), Kind.STEP, Reason.COMMAND)


def test_a_command_for_an_earlier_step_does_not_release_the_held_one():
    r = running()
    r.command(usec=time_usec_of_step(r.step - 1, DT))  # a late duplicate of the previous answer
    assert is_(r.at(0.001), Kind.HOLD, Reason.WAITING_FOR_COMMAND)
    assert r.step == 1


def test_in_manual_mode_the_command_only_paces_the_steps():
    r = running(executing=True)
    r.manual, r.executing = True, False
    assert is_(r.answered(0.001, mode=AUTO), Kind.STEP, Reason.MANUAL)  # its mode is not checked


# ---------------------------------------------------------------------- lost datagram
def test_a_step_whose_state_or_answer_was_lost_is_published_again_after_the_resend_delay():
    r = running(timeout=5.0)  # (long before the failsafe)
    assert is_(r.at(LOCKSTEP_RESEND_S - 0.001), Kind.HOLD, Reason.WAITING_FOR_COMMAND)
    assert is_(r.at(LOCKSTEP_RESEND_S + 0.001), Kind.PUBLISH_AGAIN, Reason.LOST_DATAGRAM)
    t = r.published_s - T0
    assert is_(r.at(t + LOCKSTEP_RESEND_S - 0.001), Kind.HOLD, Reason.WAITING_FOR_COMMAND)
    assert is_(r.at(t + LOCKSTEP_RESEND_S + 0.001), Kind.PUBLISH_AGAIN, Reason.LOST_DATAGRAM)
    assert r.step == 1  # it does not step on by itself
    assert is_(r.answered(t + 0.06), Kind.STEP, Reason.COMMAND)


# ---------------------------------------------------------------------- disarmed
def test_physics_is_held_while_disarmed_and_the_state_republished_every_half_fs_timeout():
    r = running()
    r.armed = False
    assert is_(r.answered(0.001, mode=0), Kind.PUBLISH_AGAIN, Reason.DISARMED)
    for t in (0.002, 0.1, 0.25):
        assert is_(r.at(t), Kind.HOLD, Reason.DISARMED)
    assert is_(r.at(0.251), Kind.PUBLISH_AGAIN, Reason.DISARMED)  # FS_TIMEOUT / 2 after the last
    # the controller answers each publication: fresh, so the hold lasts (no real time)
    for t in (0.26, 0.6, 5.0, 60.0):
        assert r.answered(t, mode=0).reason is Reason.DISARMED
    assert r.step == 1 and r.lock.active


def test_after_arming_the_command_computed_disarmed_is_stale_and_a_matching_one_steps():
    r = running()
    r.armed = False
    r.answered(0.001, mode=0)
    r.armed = True  # a ground station arms; the held command was computed for "disarmed"
    # answered with the held state again, STALE_REPEAT_S after its last publication
    assert is_(r.at(0.002), Kind.HOLD, Reason.STALE_COMMAND)
    assert is_(r.at(0.001 + STALE_REPEAT_S + 0.0001), Kind.PUBLISH_AGAIN, Reason.STALE_COMMAND)
    assert is_(r.answered(0.003, mode=ARMED), Kind.STEP, Reason.COMMAND)
    assert r.step == 2


# ---------------------------------------------------------------------- mode mismatch
@pytest.mark.parametrize("armed, manual, executing, mode, expected", [
    (False, False, False, ARMED, Reason.DISARMED),
    (False, True, False, ARMED, Reason.DISARMED),
    (True, True, False, 0, None),  # manual: the joystick drives
    (True, False, False, ARMED, None),
    (True, False, True, ARMED | AUTO, None),
    (True, False, False, 0, Reason.STALE_COMMAND),  # computed before the arming reached it
    (True, False, False, AUTO, Reason.STALE_COMMAND),
    (True, False, True, ARMED, Reason.STALE_COMMAND),  # computed before the mission started
    (True, False, False, ARMED | AUTO, Reason.STALE_COMMAND),  # ... before it ended or paused
    (True, False, True, ARMED | AUTO | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED, None),  # other bits: not read
])
def test_a_command_is_applied_only_if_computed_for_the_vehicle_state(armed, manual, executing, mode, expected):
    assert hold_reason(armed, manual, executing, mode) is expected


def test_a_stale_command_is_answered_with_the_held_state_once_and_at_most_every_repeat_interval():
    r = running(executing=False)
    r.executing = True  # the mission starts; the controller has not heard of it yet
    assert is_(r.answered(0.001), Kind.PUBLISH_AGAIN, Reason.STALE_COMMAND)
    assert is_(r.at(0.002), Kind.HOLD, Reason.STALE_COMMAND)  # once per command
    assert is_(r.at(0.05), Kind.HOLD, Reason.STALE_COMMAND)  # not even after the resend delay
    assert is_(r.answered(0.051), Kind.PUBLISH_AGAIN, Reason.STALE_COMMAND)  # a second stale one
    t = 0.051 + STALE_REPEAT_S / 2
    assert is_(r.answered(t), Kind.HOLD, Reason.STALE_COMMAND)  # a third, too soon
    assert is_(r.at(0.051 + STALE_REPEAT_S + 0.0001), Kind.PUBLISH_AGAIN, Reason.STALE_COMMAND)  # its turn
    assert is_(r.at(0.06), Kind.HOLD, Reason.STALE_COMMAND)
    assert r.step == 1
    assert is_(r.answered(0.07, mode=ARMED | AUTO), Kind.STEP, Reason.COMMAND)  # it heard
    assert r.step == 2 and r.lock.active


# ---------------------------------------------------------------------- real time and back
def test_a_silent_controller_means_real_time_with_a_statustext_then_lockstep_resumes():
    r = running(timeout=FS)
    assert is_(r.at(0.05 + 0.0001), Kind.PUBLISH_AGAIN, Reason.LOST_DATAGRAM)
    assert r.at(FS).kind is not Kind.REAL_TIME  # the last command is FS_TIMEOUT old: still fresh
    d = r.at(FS + 0.001)
    assert is_(d, Kind.REAL_TIME, Reason.CONTROLLER_SILENT, SILENT_TEXT)
    assert d.severity == mavlink.MAV_SEVERITY_WARNING and not r.lock.active
    assert is_(r.at(FS + 0.011), Kind.REAL_TIME, Reason.CONTROLLER_SILENT)  # said once
    d = r.answered(2.0)  # the controller is back, answering the state real time published
    assert is_(d, Kind.STEP, Reason.COMMAND, RESUMED_TEXT)
    assert d.severity == mavlink.MAV_SEVERITY_INFO and r.lock.active
    assert is_(r.at(2.001), Kind.HOLD, Reason.WAITING_FOR_COMMAND)  # said once


def test_a_controller_that_does_not_ask_for_lockstep_is_run_in_real_time():
    r = running()
    r.now = T0 + 0.001
    r.command(lockstep=False)
    d = r.at(0.001)
    assert is_(d, Kind.REAL_TIME, Reason.LOCKSTEP_NOT_REQUESTED, SILENT_TEXT)  # (the text it says today)
    r.now = T0 + 0.02
    r.command(lockstep=True)
    assert is_(r.at(0.02), Kind.STEP, Reason.COMMAND, RESUMED_TEXT)


def answering_stale(r: Rig, until: float, every: float = 0.01) -> Decision:
    """The controller answers every publication with a command for "not executing"; the last
    decision at ``T0 + until``."""
    t, d = 0.0, None
    while t < until:
        t = min(until, t + every)
        d = r.answered(t, mode=ARMED)
    return d


@pytest.mark.parametrize("timeout", [FS, 8.0])
def test_commands_inconsistent_for_too_long_mean_real_time_then_lockstep_when_they_match(timeout):
    r = running(timeout=timeout)
    r.executing = True  # a mission the controller cannot fly: it keeps answering "not executing"
    first = r.answered(0.001, mode=ARMED)
    assert is_(first, Kind.PUBLISH_AGAIN, Reason.STALE_COMMAND)
    limit = max(timeout, STALE_FALLBACK_S)  # counted from the first stale command, at T0 + 0.001
    d = answering_stale(r, 0.001 + limit - 0.01)
    assert d.reason is Reason.STALE_COMMAND and r.lock.active and r.step == 1
    d = answering_stale(r, 0.001 + limit + 0.02)
    falls = [x for x in r.log if x.kind is Kind.REAL_TIME]
    assert is_(falls[0], Kind.REAL_TIME, Reason.INCONSISTENT_COMMANDS, INCONSISTENT_TEXT)
    assert falls[0].severity == mavlink.MAV_SEVERITY_WARNING and not r.lock.active
    assert is_(d, Kind.REAL_TIME, Reason.INCONSISTENT_COMMANDS)  # said once, real time goes on
    t = 0.001 + limit + 0.03
    # a command that matches: real time once more (the stale clock is reset), then lockstep
    assert is_(r.answered(t, mode=ARMED | AUTO), Kind.REAL_TIME, Reason.INCONSISTENT_COMMANDS)
    assert is_(r.answered(t + 0.001, mode=ARMED | AUTO), Kind.STEP, Reason.COMMAND, RESUMED_TEXT)
    assert r.lock.active


def test_a_disarmed_hold_does_not_count_towards_the_inconsistency_limit():
    r = running()
    r.executing = True
    answering_stale(r, 3.0)  # stale for 3 s
    r.armed = False  # (republished FS_TIMEOUT/2 after the last publication, a stale answer's)
    assert is_(r.answered(3.01, mode=0), Kind.HOLD, Reason.DISARMED)
    r.armed = True
    d = None
    for i in range(1, 400):  # 3.99 s more of stale answers: 7 s in all, but never 5 s in a row
        d = r.answered(3.01 + i * 0.01, mode=ARMED)
        assert d.kind is not Kind.REAL_TIME
    assert d.reason is Reason.STALE_COMMAND and r.lock.active


# ---------------------------------------------------------------------- the hot path
def test_the_decisions_without_a_statustext_are_shared_constants():
    """~10^4 steps per second: the steady decisions are module constants, nothing allocated."""
    constants = {id(v) for v in vars(ls).values() if isinstance(v, Decision)}
    r = running(timeout=FS)
    t = 0.0
    for _ in range(200):
        t += 0.0001
        r.at(t)  # the command has not arrived yet
        t += 0.0001
        r.answered(t)
    r.at(t + 1.0)  # silent: real time (says so)
    r.at(t + 1.01)
    r.answered(t + 1.02)  # back (says so)
    r.armed = False
    r.answered(t + 1.03, mode=0)
    r.at(t + 1.04)
    steady = [d for d in r.log if d.say is None]
    assert len(steady) == len(r.log) - 2
    assert {id(d) for d in steady} <= constants
