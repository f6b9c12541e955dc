"""Issue 17: the onboard's pre-flight and supervision of a real autopilot, against stand-ins
that behave as the firmware does (landed, disarmed, pre-arm checks failing the first 5 s, an
EKF origin only after 1 s). The link and the stand-in talk in real MAVLink bytes in one
process (``autopilot_loop``), one clock for both; each test measures what went on the wire."""

from __future__ import annotations

import math

import numpy as np
import pytest
from autopilot_loop import AutopilotLoop, mavlink

from slungload.processes.autopilot_session import (
    AutopilotHeartbeat,
    AutopilotSession,
    CommandAck,
    Dialect,
    Phase,
    SendCommand,
    SessionParams,
    Stream,
)
from slungload.processes.autopilot_standin import (
    ARDUPILOT_GUIDED,
    ARDUPILOT_LOITER,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    StandinBehaviour,
    px4_custom_mode,
)

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
READY_S = 60.0  # of the loop's clock: the pre-flight takes ~9 s


def _ready(flavour: str, behaviour: StandinBehaviour | None = None, **kw) -> AutopilotLoop:
    loop = AutopilotLoop(flavour, behaviour, **kw)
    assert loop.run_until(lambda: loop.link.ready or loop.link.stopped, READY_S), loop.said
    assert loop.link.ready, loop.link.session.reason
    return loop


def test_ardupilot_preflight_guided_arm_take_off_and_no_setpoint_until_it_is_up():
    loop = _ready("ardupilot")
    ap, said = loop.ap, loop.said
    first = {}
    for t, m in loop.sent:
        if m.get_type() == "COMMAND_LONG":
            first.setdefault(m.command, t)
    ready_at = loop.t
    arm = loop.sent_commands(ARM)
    takeoff = loop.sent_commands(TAKEOFF)
    print(f"ArduPilot: streams asked from {first[INTERVAL]:.2f} s, GUIDED at "
          f"{first[SET_MODE]:.2f} s, ARM at {arm[0][0]:.2f} s, NAV_TAKEOFF at "
          f"{takeoff[0][0]:.2f} s to {takeoff[0][1].param7:.2f} m above home, ready at "
          f"{ready_at:.2f} s, altitude {-loop.p[2]:.3f} m")
    # in order: the streams, then (with the EKF origin at 1 s) GUIDED, then ARM once the
    # pre-arm checks pass (5 s: SYS_STATUS's pre-arm bit, no ARM refused on the way)
    assert first[INTERVAL] < 1.0 <= first[SET_MODE] < first[ARM] < first[TAKEOFF]
    assert len(arm) == 1 and 5.0 <= arm[0][0] <= 5.0 + 1.5 and ap.counts.arm_refusals == 0
    # NAV_TAKEOFF home-relative: the pad is 2 m under the mission altitude
    assert len(takeoff) == 1 and takeoff[0][1].param7 == pytest.approx(2.0, abs=0.01)
    # no setpoint from the take-off to ready (one would cancel it on the ground) ...
    assert not [t for t, _ in loop.setpoints_sent(after_s=takeoff[0][0]) if t <= ready_at]
    assert ap.counts.takeoffs == 1 and ap.counts.takeoffs_cancelled == 0
    # ... and ready only in the air, at the altitude
    assert ap.landed_state() == mavlink.MAV_LANDED_STATE_IN_AIR and ap.armed
    assert ap.custom_mode == ARDUPILOT_GUIDED
    assert abs(-loop.p[2] - 10.0) <= 0.3
    assert loop.link.session.stream is Stream.FLY
    # from ready on it is flown by the setpoints (the lockstep clock waits for them)
    loop.run_until(lambda: False, 1.0)
    assert ap.flown_by_setpoints(loop.t) and ap.counts.setpoints > 40
    assert any("ready" in s for s in said)


def test_px4_preflight_stream_first_then_offboard_arm_and_climb_by_setpoint():
    loop = _ready("px4")
    ap = loop.ap
    mode = loop.sent_commands(SET_MODE)
    arm = loop.sent_commands(ARM)
    before_mode = [t for t, _ in loop.setpoints_sent() if t < mode[0][0]]
    print(f"PX4: {len(before_mode)} setpoints over {mode[0][0] - before_mode[0]:.2f} s before "
          f"OFFBOARD at {mode[0][0]:.2f} s, ARM at {arm[0][0]:.2f} s, ready at {loop.t:.2f} s")
    # >= 1 s of setpoints at >= 10 Hz before OFFBOARD (PX4 checks one under COM_OF_LOSS_T)
    assert mode[0][0] - before_mode[0] >= 1.0
    assert len(before_mode) / (mode[0][0] - before_mode[0]) >= 10.0
    assert len(mode) == 1 and ap.counts.mode_changes == 1  # accepted the first time
    assert len(arm) == 1 and arm[0][0] >= 5.0 and ap.counts.arm_refusals == 0
    assert not loop.sent_commands(TAKEOFF)  # PX4: the climb is by setpoint
    # the climb: setpoints going up after the arming, none before it
    vz_before = [m.vz for t, m in loop.setpoints_sent() if t < arm[0][0]]
    vz_after = [m.vz for t, m in loop.setpoints_sent(after_s=arm[0][0]) if t <= loop.t]
    assert max(abs(v) for v in vz_before) == 0.0 and min(vz_after) < -0.5
    assert ap.custom_mode == px4_custom_mode(PX4_MAIN_OFFBOARD) and ap.armed
    assert ap.landed_state() == mavlink.MAV_LANDED_STATE_IN_AIR
    assert abs(-loop.p[2] - 10.0) <= 0.3


@pytest.mark.parametrize("flavour,result", [("ardupilot", "FAILED"),
                                            ("px4", "TEMPORARILY_REJECTED")])
def test_a_refused_arm_ends_the_preflight_with_the_autopilots_reason_and_no_arm_after(
        flavour, result):
    """An arm-time check failing (the pre-arm bit healthy): one ARM, refused as the firmware
    answers, the pre-flight ends with the autopilot's words, no ARM again in 60 s."""
    loop = AutopilotLoop(flavour, StandinBehaviour(arm_check_text="Leaning"))
    assert loop.run_until(lambda: loop.link.stopped, READY_S)
    stopped_at = loop.t
    loop.run_until(lambda: False, 60.0)
    reason = loop.link.session.reason
    told = [t.text for t in loop.link.told]
    print(f"{flavour}: stopped at {stopped_at:.2f} s: {reason}; ARMs sent "
          f"{len(loop.sent_commands(ARM))}, in the 60 s after: "
          f"{len(loop.sent_commands(ARM)) - 1}")
    assert reason == f"ARM refused ({result}): Arm: Leaning"
    assert f"stopped: ARM refused ({result}): Arm: Leaning" in told
    assert "autopilot: Arm: Leaning" in told  # its STATUSTEXT relayed as it came
    assert len(loop.sent_commands(ARM)) == 1 and loop.ap.counts.arm_refusals == 1
    assert not loop.link.ready and loop.link.session.stream is Stream.NONE
    assert not loop.setpoints_sent(after_s=stopped_at + 0.05)
    assert not loop.ap.armed


def test_prearm_checks_never_passing_end_the_preflight_without_an_arm():
    loop = AutopilotLoop("ardupilot", StandinBehaviour(prearm_fail_s=1e6))
    assert loop.run_until(lambda: loop.link.stopped, 200.0)
    deadline = SessionParams(10.0).prearm_deadline_s
    print(f"stopped at {loop.t:.1f} s: {loop.link.session.reason}")
    assert not loop.sent_commands(ARM) and loop.ap.counts.arm_refusals == 0
    assert loop.link.session.reason == (f"its pre-arm checks did not pass in {deadline:g} s "
                                        "(PreArm: Gyros inconsistent)")


def test_no_local_position_before_the_ekf_origin_and_nothing_flown_until_then():
    loop = AutopilotLoop("ardupilot", StandinBehaviour(origin_after_s=8.0))
    loop.run_until(lambda: loop.link.phase is not Phase.ORIGIN and loop.t > 1.0, 20.0)
    states = [t for t, m in loop.received if m.get_type() == "LOCAL_POSITION_NED"]
    asks = [t for t, m in loop.sent_commands(mavlink.MAV_CMD_REQUEST_MESSAGE)]
    print(f"first LOCAL_POSITION_NED at {states[0]:.2f} s; {len(asks)} origin requests, "
          f"origin phase left at {loop.t:.2f} s")
    assert 8.0 <= states[0] <= 8.05
    assert len(asks) >= 7 and loop.t >= 8.0
    assert not [t for t, _ in loop.sent_commands(SET_MODE) if t < 8.0]


@pytest.mark.parametrize("boot_s", [0.0, 1800.0])
def test_each_autopilots_clock_is_put_on_the_mission_clock(boot_s):
    """A stand-in booted half an hour before the simulation's 0: its states' time_boot_ms are
    its own; the link maps them onto the mission clock by its SYSTEM_TIME (GPS time) before
    anything flies."""
    loop = _ready("ardupilot", StandinBehaviour(boot_s=boot_s))
    t_state, state = [(t, m) for t, m in loop.received
                      if m.get_type() == "LOCAL_POSITION_NED"][-1]
    mapped = loop.link.mission_time_s(state.time_boot_ms)
    print(f"boot {boot_s:g} s: the newest state stamped {state.time_boot_ms} ms of its clock, "
          f"mission time {mapped:.3f} s, sent at simulation time {t_state:.3f} s")
    assert state.time_boot_ms == round((t_state + boot_s) * 1e3)
    assert mapped == pytest.approx(t_state, abs=1e-3)
    modes = loop.sent_commands(SET_MODE)
    clock_at = min(t for t, m in loop.received if m.get_type() == "SYSTEM_TIME"
                   and m.time_unix_usec > 0)
    assert modes[0][0] >= clock_at  # nothing flown before its clock was known
    assert any(f"booted {boot_s:.1f} s before" in s for s in loop.said)


def test_stream_requests_are_sent_again_until_acknowledged():
    loop = AutopilotLoop("px4")
    dropped = []
    take = loop.wire.take

    def lossy(msg, t, alt):  # the first three stream requests never arrive
        if (msg.get_type() == "COMMAND_LONG" and msg.command == INTERVAL and len(dropped) < 3):
            dropped.append(t)
            return [], None
        return take(msg, t, alt)

    loop.wire.take = lossy
    loop.run_until(lambda: loop.link.phase not in (Phase.HEARTBEAT, Phase.STREAMS), 30.0)
    sent = loop.sent_commands(INTERVAL)
    asked = [m.param1 for _, m in sent]
    n = sum(hz > 0 for _, hz in SessionParams(10.0).streams_hz)
    print(f"{len(sent)} SET_MESSAGE_INTERVAL sent for {n} streams, 3 lost, resent "
          f"{sent[1][0] - sent[0][0]:.2f} s apart")
    assert len(sent) == n + 3
    assert asked[:4] == [mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED] * 4  # until acknowledged
    assert sent[1][0] - sent[0][0] == pytest.approx(0.5, abs=0.011)
    assert loop.ap.rates.interval_s["LOCAL_POSITION_NED"] == pytest.approx(0.02)
    assert loop.ap.rates.interval_s["HEARTBEAT"] == pytest.approx(0.2)


@pytest.mark.parametrize("flavour,to", [("ardupilot", ARDUPILOT_LOITER),
                                        ("px4", px4_custom_mode(PX4_MAIN_POSCTL))])
def test_a_pilots_mode_switch_in_flight_stops_the_stream_until_the_gcs_asks(flavour, to):
    loop = AutopilotLoop(flavour, StandinBehaviour(rc_switch_after_s=2.0))
    assert loop.run_until(lambda: loop.link.stopped, READY_S)
    switch = loop.ap.counts.rc_switched_at_s
    assert switch == pytest.approx(loop.ap.counts.first_flown_s + 2.0, abs=0.011)
    noticed = loop.t
    loop.run_until(lambda: False, 20.0)
    after = loop.setpoints_sent(after_s=noticed + 0.011)
    print(f"{flavour}: switched at {switch:.2f} s, stopped at {noticed:.2f} s "
          f"({noticed - switch:.2f} s): {loop.link.session.reason}; setpoints after it "
          f"{len(after)}, the stand-in took {loop.ap.counts.setpoints_after_rc_switch} after "
          "the switch")
    assert loop.ap.custom_mode == to and loop.ap.rc_switched
    assert noticed - switch <= 0.25  # its HEARTBEAT at 5 Hz
    assert not after and loop.link.session.stream is Stream.NONE
    assert loop.ap.counts.setpoints_after_rc_switch <= 0.25 / 0.02 + 1
    assert "its mode changed to" in loop.link.session.reason
    assert any(t.text.startswith("stopped: its mode changed") for t in loop.link.told)
    assert loop.ap.custom_mode == to  # not taken back unasked
    # the ground station asks: its velocity mode again, no arming, no take-off, then flown
    arms, takeoffs = len(loop.sent_commands(ARM)), len(loop.sent_commands(TAKEOFF))
    loop.link.take_back()
    assert loop.run_until(lambda: loop.link.ready, 30.0), loop.link.session.reason
    assert loop.ap.in_velocity_mode and loop.ap.armed
    assert len(loop.sent_commands(TAKEOFF)) == takeoffs  # in the air: no take-off
    assert len(loop.sent_commands(ARM)) <= arms + 1  # armed already: accepted at once
    loop.run_until(lambda: False, 1.0)
    assert loop.ap.flown_by_setpoints(loop.t)


@pytest.mark.parametrize("old", [False, True])
def test_the_mask_follows_the_autopilots_version_and_the_heading_is_always_held(old):
    """ArduCopter 4.5.7 takes velocity + acceleration; 4.0.7 stops on that mask, so its
    setpoints go velocity-only; every one holds the mission's heading (yaw 0)."""
    from mavlink_fleet import contract

    loop = _ready("ardupilot", StandinBehaviour(old_mask_handling=old))
    loop.link.setpoint(np.array([1.0, 0.0]), 0.0, np.array([0.3, 0.0]))  # flying, with FF
    loop.step()
    last = loop.setpoints_sent()[-1][1]
    want = contract.VELOCITY_YAW_TYPE_MASK if old else contract.VELOCITY_ACCEL_YAW_TYPE_MASK
    print(f"version {loop.link.version}: mask {last.type_mask:#06x}, yaw {last.yaw}, "
          f"ignored by the stand-in {loop.ap.counts.setpoints_ignored}")
    assert loop.link.version == ((4, 0, 7) if old else (4, 5, 7))
    assert last.type_mask == want and last.yaw == 0.0 and loop.link.accel_ok is not old
    assert loop.ap.counts.setpoints_ignored == 0  # nothing it would drop
    assert loop.ap.counts.setpoints_with_yaw == loop.ap.counts.setpoints


def test_a_disarm_in_flight_stops_the_session():
    loop = _ready("ardupilot")
    loop.ap.landed = True  # on the ground again (landed), then disarmed by its own check
    loop.ap._disarm(loop.t, (0.0,) * 7)
    assert loop.run_until(lambda: loop.link.stopped, 2.0)
    assert loop.link.session.reason.startswith("it disarmed")


def test_airborne_ardupilot_is_not_taken_off_again_and_nav_takeoff_in_the_air_fails():
    loop = _ready("ardupilot", StandinBehaviour(start_landed=False))
    assert not loop.sent_commands(TAKEOFF)
    assert any("already in the air: no take-off" in t.text for t in loop.link.told)
    # the firmware's answer to a take-off in the air ("can't takeoff again")
    result = loop.ap.command(loop.t, TAKEOFF, (0, 0, 0, 0, 0, 0, 5.0), -loop.p[2])
    assert result == mavlink.MAV_RESULT_FAILED


# -- the session's rules, alone ------------------------------------------------------------------
def _session_at_mode(dialect: Dialect) -> AutopilotSession:
    s = AutopilotSession(SessionParams(10.0, need_origin=False, need_clock=False,
                                       streams_hz=()))
    s.handle(AutopilotHeartbeat(dialect, False, 0), 0.0)
    return s


def test_a_temporarily_rejected_mode_change_is_retried_until_its_deadline():
    s = _session_at_mode(Dialect.ARDUPILOT)
    sent, t = [], 0.0
    while not s.stopped and t < 60.0:
        for a in s.tick(t):
            if isinstance(a, SendCommand) and a.command == SET_MODE:
                sent.append(t)
                s.handle(CommandAck(SET_MODE, mavlink.MAV_RESULT_TEMPORARILY_REJECTED), t)
        t = round(t + 0.01, 9)
    deadline = SessionParams(10.0).command_deadline_s
    print(f"mode change sent {len(sent)} times over {sent[-1] - sent[0]:.1f} s, stopped at "
          f"{t:.2f} s: {s.reason}")
    assert s.stopped and deadline <= t <= deadline + 0.6
    assert len(sent) == pytest.approx(deadline / 0.5 + 1, abs=1)
    assert np.allclose(np.diff(sent), 0.5, atol=0.011)


@pytest.mark.parametrize("result", [mavlink.MAV_RESULT_FAILED, mavlink.MAV_RESULT_DENIED,
                                    mavlink.MAV_RESULT_UNSUPPORTED])
def test_a_final_refusal_of_the_mode_change_stops_at_once(result):
    s = _session_at_mode(Dialect.ARDUPILOT)
    actions = s.tick(0.0)
    assert [a.command for a in actions if isinstance(a, SendCommand)] == [SET_MODE]
    s.handle(CommandAck(SET_MODE, result), 0.1)
    assert s.stopped and not [a for a in s.tick(30.0) if isinstance(a, SendCommand)]
    assert math.isfinite(s._phase_at)
