"""The host link against the belt emulator over a real pty with real pyserial."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from firmware_bridge.emulator import FAILSAFE_LIMIT_S
from firmware_bridge.link import BeltLink, LinkError, LinkSettings, LinkState, NackError
from firmware_bridge.protocol import MotorSetting, NackCode
from firmware_bridge.spawn import EmulatorProcess, MotorState, spawn_emulator

MOTORS = 8


@pytest.fixture
def emulator() -> Iterator[EmulatorProcess]:
    with spawn_emulator(motors=MOTORS) as emu:
        yield emu


def motor_values(log: list[MotorState], motor: int) -> list[int]:
    """The successive distinct non-zero values one motor took."""
    out: list[int] = []
    for state in log:
        value = state.motors[motor]
        if value and (not out or out[-1] != value):
            out.append(value)
    return out


def test_hello_then_commands_reach_the_motors(emulator: EmulatorProcess) -> None:
    with BeltLink.open(emulator.port, expected_motors=MOTORS) as link:
        assert link.state is LinkState.CONNECTED
        info = link.info
        assert info is not None and info.motor_count == MOTORS and info.version == 1
        link.set_motors([MotorSetting(2, 120), MotorSetting(6, 40)])
        assert link.status().active_mask == (1 << 2) | (1 << 6)
        link.pattern([0, 1], 200, 60, 40, 2)
        on = emulator.wait_for(lambda s: s.motors[:3] == (200, 200, 120), 2.0)
        assert on is not None
        link.stop_all()
        off = emulator.wait_for(lambda s: not any(s.motors), 2.0, after=1)
        assert off is not None
        with pytest.raises(NackError) as refused:
            link.set_motors([MotorSetting(MOTORS, 10)])
        assert refused.value.code is NackCode.BAD_MOTOR
        assert link.state is LinkState.CONNECTED  # a refusal is an answer, not a lost link


def test_spy_url_opens_the_same_pty_and_logs_the_traffic(
    emulator: EmulatorProcess, tmp_path: Path
) -> None:
    spy = tmp_path / "spy.txt"
    with BeltLink.open(f"spy://{emulator.port}?file={spy}") as link:
        link.set_motors([MotorSetting(4, 77)])
        assert emulator.wait_for(lambda s: s.motors[4] == 77, 2.0) is not None
    text = spy.read_text()
    assert "TX" in text and "RX" in text


def test_loop_url_is_not_a_belt() -> None:
    settings = LinkSettings(connect_timeout_s=0.5)
    with pytest.raises(LinkError, match="not by a belt"):
        BeltLink.open("loop://", settings=settings)


def test_wrong_motor_count_is_refused_at_once(emulator: EmulatorProcess) -> None:
    started = time.monotonic()
    with pytest.raises(LinkError, match="8 motors, expected 12"):
        BeltLink.open(emulator.port, expected_motors=12)
    assert time.monotonic() - started < LinkSettings().connect_timeout_s


def test_missing_device_is_an_error() -> None:
    settings = LinkSettings(connect_timeout_s=0.3)
    with pytest.raises(LinkError, match="cannot open"):
        BeltLink.open("/dev/does-not-exist-belt", settings=settings)


def test_close_stops_the_motors_and_is_idempotent(emulator: EmulatorProcess) -> None:
    link = BeltLink.open(emulator.port)
    link.set_motors([MotorSetting(m, 90) for m in range(MOTORS)])
    assert emulator.wait_for(lambda s: all(s.motors), 2.0) is not None
    closed_at = time.monotonic()
    link.close()
    link.close()
    off = emulator.wait_for(lambda s: not any(s.motors), 2.0, after=1)
    assert off is not None
    # STOP, not the fail-safe (which would take 400 ms and say so on stderr), turned them off.
    assert off.t - closed_at < 0.35
    assert "failsafe" not in emulator.stderr_text
    with pytest.raises(LinkError, match="closed"):
        link.stop_all()


def test_commands_from_many_threads_all_arrive(emulator: EmulatorProcess) -> None:
    errors: list[BaseException] = []
    with BeltLink.open(emulator.port) as link:

        def worker(motor: int) -> None:
            try:
                for level in range(1, 11):
                    link.set_motors([MotorSetting(motor, level * 10 + motor)])
            except BaseException as exc:  # re-raised below, in the test thread
                errors.append(exc)

        threads = [threading.Thread(target=worker, args=(m,)) for m in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors
        assert link.status().active_mask == 0b1111
    # the log is read from the emulator by a thread of its own: under load its last lines can
    # come after the link closes (seen once in a clean clone's CI), so wait for each last value
    for motor in range(4):
        assert emulator.wait_for(lambda s, m=motor: s.motors[m] == 100 + m, 2.0) is not None
    log = emulator.log
    for motor in range(4):
        assert motor_values(log, motor)[:10] == [level * 10 + motor for level in range(1, 11)]


HOST_SCRIPT = """
import sys, time
from firmware_bridge.link import BeltLink
from firmware_bridge.protocol import MotorSetting
link = BeltLink.open(sys.argv[1])
link.set_motors([MotorSetting(m, 150) for m in range(int(sys.argv[2]))])
link.pattern([1], 220, 50, 50, 0)
print("on", flush=True)
time.sleep(60)
"""


def test_killed_host_leaves_every_motor_off_within_500_ms(emulator: EmulatorProcess) -> None:
    host = subprocess.Popen(
        [sys.executable, "-c", HOST_SCRIPT, emulator.port, str(MOTORS)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert host.stdout is not None
        assert host.stdout.readline().strip() == "on"
        # Longer than twice the fail-safe: the host's heartbeats must keep the motors on.
        time.sleep(2.5 * FAILSAFE_LIMIT_S)
        killed_at = time.monotonic()
        host.kill()
    finally:
        host.kill()
        host.wait()
        if host.stdout is not None:
            host.stdout.close()
    before = [s for s in emulator.log if s.t <= killed_at]
    assert before[-1].motors[0] == 150
    on_since = next(i for i, s in enumerate(before) if s.motors[0] == 150)
    assert all(s.motors[0] == 150 for s in before[on_since:])
    off = emulator.wait_for(lambda s: s.t > killed_at and not any(s.motors), 2.0)
    assert off is not None
    assert off.t - killed_at <= FAILSAFE_LIMIT_S
    assert "failsafe: all motors off" in emulator.stderr_text


@pytest.mark.parametrize("unplug", ["kill", "terminate"])
def test_replugged_emulator_reconnects_within_2_s(emulator: EmulatorProcess, unplug: str) -> None:
    states: list[LinkState] = []
    with BeltLink.open(emulator.port, on_state_change=states.append) as link:
        link.set_motors([MotorSetting(3, 60)])
        {"kill": emulator.kill, "terminate": emulator.terminate}[unplug]()
        assert link.wait_for_state(LinkState.LOST, 2.0)
        with pytest.raises(LinkError, match="lost"):
            link.set_motors([MotorSetting(3, 61)])
        plugged_at = time.monotonic()
        emulator.start()
        assert link.wait_for_state(LinkState.CONNECTED, 2.0)
        reconnect_s = time.monotonic() - plugged_at
        link.set_motors([MotorSetting(5, 99)])
        assert emulator.wait_for(lambda s: s.motors[5] == 99, 2.0) is not None
    assert reconnect_s < 2.0
    assert states[:3] == [LinkState.CONNECTED, LinkState.LOST, LinkState.CONNECTED]
    assert link.stats.connects == 2 and link.stats.losses == 1


def _retrying_set(link: BeltLink, motor: int, value: int) -> None:
    for _ in range(3):
        try:
            link.set_motors([MotorSetting(motor, value)])
            return
        except LinkError:
            link.wait_for_state(LinkState.CONNECTED, 3.0)
    raise AssertionError(f"SET {value} never acknowledged")


@pytest.mark.parametrize("fault", ["--drop", "--corrupt"])
def test_lossy_line_is_survived_by_retransmission(fault: str) -> None:
    with (
        spawn_emulator(motors=MOTORS, extra_args=(fault, "0.25", "--seed", "3")) as emu,
        BeltLink.open(emu.port) as link,
    ):
        for value in range(1, 16):
            _retrying_set(link, 0, value * 10)
        stats = link.stats
        stderr = emu.stderr_text
        assert emu.wait_for(lambda s: s.motors[0] == 150, 2.0) is not None
        log = emu.log
    assert motor_values(log, 0)[-15:] == [v * 10 for v in range(1, 16)]
    assert stats.retransmissions >= 1
    assert LinkState.DEGRADED in [s for _, s in stats.state_changes]
    if fault == "--corrupt":
        assert "rejected frame" in stderr


def test_too_slow_belt_is_not_connected() -> None:
    settings = LinkSettings(connect_timeout_s=1.0)
    with (
        spawn_emulator(motors=MOTORS, extra_args=("--delay-ms", "450")) as emu,
        pytest.raises(LinkError, match="no belt answered HELLO"),
    ):
        BeltLink.open(emu.port, settings=settings)


def test_disconnect_is_detected_as_lost() -> None:
    with (
        spawn_emulator(motors=MOTORS, extra_args=("--disconnect-after", "0.6")) as emu,
        BeltLink.open(emu.port) as link,
    ):
        assert link.state is LinkState.CONNECTED
        assert link.wait_for_state(LinkState.LOST, 3.0)
        with pytest.raises(LinkError, match="lost"):
            link.stop_all()
        (reason,) = link.stats.loss_reasons
    assert any(word in reason for word in ("read failed", "write failed", "no answer")), reason


def test_rebooted_firmware_is_greeted_again() -> None:
    with (
        spawn_emulator(motors=MOTORS, extra_args=("--reboot-after", "0.5")) as emu,
        BeltLink.open(emu.port) as link,
    ):
        link.set_motors([MotorSetting(6, 80)])
        # The reboot turns the motor off; the next frame is refused NO_SESSION; HELLO again.
        assert emu.wait_for(lambda s: s.motors[6] == 0, 3.0, after=2) is not None
        deadline = time.monotonic() + 3.0
        while link.stats.connects < 2 and time.monotonic() < deadline:
            link.wait_for_state(LinkState.CONNECTED, 0.1)
        assert link.stats.connects == 2
        assert link.wait_for_state(LinkState.CONNECTED, 2.0)
        link.set_motors([MotorSetting(6, 81)])
        assert emu.wait_for(lambda s: s.motors[6] == 81, 2.0) is not None
        reasons = list(link.stats.loss_reasons)
    assert len(reasons) == 1 and "NO_SESSION" in reasons[0]


def test_one_lost_frame_degrades_the_link_and_clean_exchanges_restore_it() -> None:
    # Frame 1 is HELLO, frame 2 our first SET: it is lost once and retransmitted.
    with (
        spawn_emulator(motors=MOTORS, extra_args=("--drop-frames", "2")) as emu,
        BeltLink.open(emu.port) as link,
    ):
        link.set_motors([MotorSetting(0, 10)])
        assert link.state is LinkState.DEGRADED
        assert link.stats.retransmissions == 1
        for value in range(11, 11 + link.settings.recover_after):
            link.set_motors([MotorSetting(0, value)])
        assert link.state is LinkState.CONNECTED
        assert emu.wait_for(lambda s: s.motors[0] == 13, 2.0) is not None
        log = emu.log
    assert motor_values(log, 0)[:4] == [10, 11, 12, 13]
    changes = [s for _, s in link.stats.state_changes]
    assert changes[:3] == [LinkState.CONNECTED, LinkState.DEGRADED, LinkState.CONNECTED]
