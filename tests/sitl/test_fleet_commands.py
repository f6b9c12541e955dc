"""A peer ground station's fleet commands through the ground station (issue 14), in process,
over real UDP sockets on 127.0.0.1 with real MAVLink bytes: the physics and the onboards are
sockets that record what reaches them, the peer (as QGroundControl or MAVSDK) a Link.

Land (NAV_LAND to a UAV's autopilot): answered ACCEPTED as that vehicle, through the physics
(``contract.vehicle_answer``); every started onboard gets NAV_LAND until it acknowledges; the
fleet's mode is Land; the mission ends once every UAV is down. A peer that never said it is a
ground station is DENIED; return to launch on a trajectory mission goes on to the vehicle (which
answers UNSUPPORTED)."""

from __future__ import annotations

import contextlib
import os
import socket
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from mavlink_fleet import contract, transport, vehicle_report  # noqa: E402
from slungload.mission import load_mission  # noqa: E402
from slungload.processes.gcs_node import GroundStation  # noqa: E402

WAIT_S = 30.0


class _Ear:
    """A UDP socket standing in for a process: every message that reaches it, parsed."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr = self.sock.getsockname()
        self.heard: list = []

    def read(self) -> list:
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return self.heard
            self.heard += mavlink.MAVLink(None).parse_buffer(data) or []


@contextlib.contextmanager
def _flying(mission_name: str):
    """A ground station flying ``mission_name`` with every onboard started: (it, the physics'
    ear, the onboards' ears, a peer ground station's Link); every socket closed after."""
    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    gs = GroundStation(load_mission(mission_name), link)
    physics, onboards = _Ear(), {i: _Ear() for i in range(1, gs.m + 1)}
    gs.physics_addr = physics.addr
    for i, ear in onboards.items():
        gs.onboard[i] = ear.addr
    gs.flying, gs.started = True, set(onboards)
    peer = transport.Link(0, src_system=245, src_component=190)
    try:
        yield gs, physics, onboards, peer
    finally:
        for ear in [physics, *onboards.values()]:
            ear.sock.close()
        peer.close()
        link.close()


def _pump_until(gs, cond, what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not cond():
        assert time.monotonic() < deadline, what
        gs._pump(0.02)
        gs._landing()


def _send(peer, gs, msg) -> None:
    peer.send(msg, ("127.0.0.1", gs.link.port))


def _land(peer, target: int):
    return peer.mav.command_long_encode(target, contract.COMP_AUTOPILOT,
                                        mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)


def _answers(ear: _Ear) -> list:
    return [m for m in ear.read() if m.get_type() == "COMMAND_ACK"]


def test_a_peers_land_lands_the_fleet_and_ends_the_mission():
    with _flying("paper-obstacles") as (gs, physics, onboards, peer):
        # no MAV_TYPE_GCS heartbeat yet: denied, nothing else happens
        _send(peer, gs, _land(peer, 2))
        _pump_until(gs, lambda: _answers(physics), "the first land was not answered")
        ack = _answers(physics)[-1]
        assert (ack.command, ack.result, ack.result_param2) == (
            mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_DENIED, 2)
        assert gs.landing_since is None
        # a ground station's heartbeat, then land: accepted as vehicle 2 (through the physics)
        _send(peer, gs, peer.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        _send(peer, gs, _land(peer, 2))
        _pump_until(gs, lambda: len(_answers(physics)) >= 2, "the land was not answered")
        ack = _answers(physics)[-1]
        assert (ack.command, ack.result, ack.result_param2) == (
            mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_ACCEPTED, 2)
        assert (ack.target_system, ack.target_component) == (245, 190)  # the peer's answer
        assert gs.fleet_mode() == vehicle_report.MODE_LAND
        modes = [contract.parse_fleet_mode(m) for m in physics.read()
                 if m.get_type() == "COMMAND_LONG"]
        assert modes and modes[-1] == vehicle_report.MODE_LAND  # said to the physics
        # every onboard is told to land (and no way-point streams meanwhile)
        _pump_until(gs, lambda: all(any(m.get_type() == "COMMAND_LONG"
                                        and m.command == mavlink.MAV_CMD_NAV_LAND
                                        for m in ear.read()) for ear in onboards.values()),
                    "not every onboard was told to land")
        assert not any(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
                       for ear in onboards.values() for m in ear.heard)
        # the mission ends once every UAV is down, not before
        land_alt = gs.mission.failsafe.land_altitude_m
        gs._latest_uav = {i: np.array([5.0, 5.0, -alt]) for i, alt in enumerate(
            (land_alt, land_alt + 0.05, land_alt, land_alt + 2.0))}
        gs._landing()
        assert not gs.over
        gs._latest_uav[3] = np.array([5.0, 5.0, -(land_alt + 0.08)])
        gs._landing()
        assert gs.over and gs._ended_by() == "landed (a ground station's command)"


def test_return_to_launch_on_a_trajectory_mission_goes_on_to_the_vehicle():
    """klausen-circle has no planner to fly another route: the ground station does not take
    the RTL; routed to vehicle 1's autopilot (the physics), which answers it itself."""
    with _flying("klausen-circle") as (gs, physics, onboards, peer):
        _send(peer, gs, peer.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        _send(peer, gs, peer.mav.command_long_encode(
            1, contract.COMP_AUTOPILOT, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0,
            0, 0, 0, 0, 0, 0, 0))
        _pump_until(gs, lambda: any(m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 245
                                    for m in physics.read()), "the RTL was not routed on")
        assert gs.return_goal_ne_m is None and gs.fleet_mode() == vehicle_report.MODE_OFFBOARD
        assert not _answers(physics)  # no answer of the ground station's own


@pytest.mark.parametrize("mode", [(4, 6), (4, 5)])
def test_px4_land_and_return_modes_are_the_fleet_commands(mode):
    """DO_SET_MODE to PX4's AUTO/LAND or AUTO/RTL (what QGroundControl's mode menu sends)."""
    with _flying("paper-obstacles") as (gs, physics, onboards, peer):
        _send(peer, gs, peer.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        _send(peer, gs, peer.mav.command_long_encode(
            3, contract.COMP_AUTOPILOT, mavlink.MAV_CMD_DO_SET_MODE, 0,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *mode, 0, 0, 0, 0))
        _pump_until(gs, lambda: _answers(physics), "the mode change was not answered")
        assert _answers(physics)[-1].result == mavlink.MAV_RESULT_ACCEPTED
        if mode == (4, 6):
            assert gs.landing_since is not None
        else:
            assert gs.return_goal_ne_m is not None and gs.paused  # braking before it returns


def _arm(peer, target: int):
    return peer.mav.command_long_encode(target, contract.COMP_AUTOPILOT,
                                        mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                        1, 0, 0, 0, 0, 0, 0)


def _arms_to(ear: _Ear) -> int:
    return sum(m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
               and m.param1 == 1.0 and m.get_srcSystem() == contract.SYS_GCS for m in ear.read())


def test_a_stopped_onboard_is_asked_back_only_by_a_peers_arm():
    """Issue 17: onboard 2's autopilot left its velocity mode mid-flight (HEARTBEAT EMERGENCY).
    The ground station holds the fleet and sends it nothing that would take the vehicle back
    (its rejoin's ARM, meant for a restarted onboard, included). A peer's ARM to UAV 2 is
    answered ACCEPTED as vehicle 2, and the ground station asks onboard 2 (ARM, re-sent until
    it is no longer stopped); an ARM to a UAV that is not stopped goes on to its autopilot."""
    with _flying("paper-obstacles") as (gs, physics, onboards, peer):
        onboard_2 = transport.Link(0, src_system=2, src_component=contract.COMP_ONBOARD)
        beat = lambda state: onboard_2.send(contract.heartbeat(  # noqa: E731
            onboard_2.mav, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
            state=state), ("127.0.0.1", gs.link.port))
        gs.onboard[2] = ("127.0.0.1", onboard_2.port)  # where onboard 2 is (its heartbeats)
        gs.rejoining[2] = -1.0  # as if it had just been restarted (its rejoin would ARM it)
        onboard_2.send(onboard_2.mav.statustext_encode(
            mavlink.MAV_SEVERITY_CRITICAL, b"stopped: its mode changed to LOITER", 1, 0),
            ("127.0.0.1", gs.link.port))
        beat(mavlink.MAV_STATE_EMERGENCY)
        _pump_until(gs, lambda: gs.process_state.get("onboard 2") == "stopped",
                    "onboard 2's stop was not heard")
        assert gs.paused and 2 not in gs.rejoining
        quiet_until = time.monotonic() + 2.0  # four retry periods: nothing may ARM it
        while time.monotonic() < quiet_until:
            gs._pump(0.02)
            gs._rejoin()
            gs._ask_back()
            gs._hold_or_continue()
        heard_2 = [m for m, _, _ in onboard_2.poll(0.0)]
        assert not [m for m in heard_2 if m.get_type() == "COMMAND_LONG"
                    and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
        _send(peer, gs, peer.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        _send(peer, gs, _arm(peer, 3))  # not stopped: its autopilot answers it
        _pump_until(gs, lambda: any(m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 245
                                    for m in physics.read()), "the ARM to 3 was not routed on")
        assert not _answers(physics) and not gs.taking_back
        _send(peer, gs, _arm(peer, 2))
        _pump_until(gs, lambda: _answers(physics), "the ARM to 2 was not answered")
        ack = _answers(physics)[-1]
        assert (ack.command, ack.result, ack.result_param2) == (
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED, 2)
        arms = []

        def asked_twice() -> bool:
            gs._pump(0.02)
            gs._ask_back()
            arms.extend(m for m, _, _ in onboard_2.poll(0.0) if m.get_type() == "COMMAND_LONG"
                        and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
            return len(arms) >= 2

        _pump_until(gs, asked_twice, "onboard 2 was not asked (again) for its vehicle")
        assert all(m.param1 == 1.0 and m.get_srcSystem() == contract.SYS_GCS for m in arms)
        beat(mavlink.MAV_STATE_BOOT)  # it took it: its pre-flight runs
        _pump_until(gs, lambda: gs.process_state.get("onboard 2") == "boot",
                    "onboard 2's pre-flight was not heard")
        gs._ask_back()
        assert not gs.taking_back and 2 in gs.rejoining  # from here it rejoins, as on a restart
        # its rejoin's window, the fleet held: where it is now, from the clock's next instant
        # (not the planned way-points ahead of the standing reference, nor the old clock's)
        here = np.array([12.5, 7.25, -10.0])
        gs._latest_uav[1], gs.sim_time_s = here, 31.2
        gs._rejoin()
        wps = []
        _pump_until(gs, lambda: wps.extend(
            m for m, _, _ in onboard_2.poll(0.02)
            if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED") or len(wps) >= gs.mission.mpc.horizon,
            "onboard 2's rejoin window did not come")
        dt = gs.mission.mpc.dt_s
        assert [m.time_boot_ms for m in wps[:gs.mission.mpc.horizon]] == [
            round((31.5 + j * dt) * 1e3) for j in range(gs.mission.mpc.horizon)]
        assert all((m.x, m.y) == pytest.approx((12.5, 7.25)) for m in wps)
        onboard_2.close()
