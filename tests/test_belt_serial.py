"""The belt from wearaid's side: open_belt, the serial backend, and the ``wearaid belt`` commands,
all against the emulator over a real pty."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from firmware_bridge.link import BeltLink, LinkState
from firmware_bridge.spawn import MotorState, spawn_emulator
from wearaid.belt.base import HapticBelt, PulseCommand
from wearaid.belt.config import BeltConfig, BeltLinkConfig
from wearaid.belt.policy import BeltPolicyState, plan_belt
from wearaid.belt.serial_belt import open_belt
from wearaid.cli import main
from wearaid.errors import DeviceError
from wearaid.hazards.types import Hazard, HazardType

SIM = replace(BeltConfig(), port="emulator")


def rising_edges(log: list[MotorState], motors: int) -> list[int]:
    """How many times each motor went from off to on."""
    edges = [0] * motors
    previous = (0,) * motors
    for state in log:
        assert len(state.motors) == motors
        for m in range(motors):
            if state.motors[m] and not previous[m]:
                edges[m] += 1
        previous = state.motors
    return edges


def test_emulator_port_starts_the_emulator_and_drives_it(tmp_path: Path) -> None:
    log_path = tmp_path / "belt.jsonl"
    belt = open_belt(SIM, emulator_log=log_path)
    with belt:
        assert isinstance(belt, HapticBelt)
        assert belt.motor_count == SIM.motors
        assert belt.state is LinkState.CONNECTED
        emulator = belt.emulator
        assert emulator is not None and emulator.running
        hazard = Hazard(HazardType.STEP_DOWN, 1.2, 90.0, -0.15, 1.0, 0.9, 7)
        plan = plan_belt([hazard], 0.0, BeltPolicyState(), SIM)
        belt.drive(plan.commands)
        on = emulator.wait_for(lambda s: s.motors[2] > 0, 2.0)
        assert on is not None
        assert on.motors[2] == round(plan.commands[0].intensity * 255)
        assert belt.status().battery_percent == 80
        belt.set_motor(5, 0.5, 0.1)
        assert emulator.wait_for(lambda s: s.motors[5] == 128, 2.0) is not None
    belt.close()  # twice is safe
    assert belt.closed and not emulator.running
    lines = [json.loads(line) for line in log_path.read_text().splitlines()]
    assert len(lines) >= 3
    assert any(line["motors"][2] > 0 for line in lines)
    assert lines[-1]["motors"] == [0] * SIM.motors


def test_a_missing_device_is_a_device_error() -> None:
    config = replace(BeltConfig(), port="/dev/no-such-wearaid-belt")
    with pytest.raises(
        DeviceError, match=r"belt\.port: '/dev/no-such-wearaid-belt' does not exist"
    ):
        open_belt(config)


def test_a_belt_with_another_motor_count_is_a_device_error() -> None:
    with spawn_emulator(motors=12) as emu:
        config = replace(BeltConfig(), port=emu.port, motors=8)
        with pytest.raises(DeviceError, match="12 motors, expected 8"):
            open_belt(config)


def test_driving_a_lost_belt_is_a_device_error() -> None:
    fast = replace(BeltLinkConfig(), reconnect_initial_s=0.05, reconnect_max_s=0.1)
    with spawn_emulator(motors=8) as emu:
        belt = open_belt(replace(BeltConfig(), port=emu.port, link=fast))
        with belt:
            emu.kill()
            assert belt.link.wait_for_state(LinkState.LOST, 2.0)
            assert belt.state is LinkState.LOST
            with pytest.raises(DeviceError, match="lost"):
                belt.drive([PulseCommand(0, 0.5, 0.1, 0.1, 2)])
            with pytest.raises(DeviceError):
                belt.stop_all()


def test_belt_test_command_activates_every_motor_exactly_once(
    capsys: pytest.CaptureFixture[str],
) -> None:
    motors = 6
    with spawn_emulator(motors=motors) as emu:
        status = main(
            ["belt", "test", "--port", emu.port, "--on-ms", "300", "--gap-ms", "40", "--json"]
        )
        emu.wait_for(lambda s: False, 0.1)  # let the last log line arrive
        log = emu.log
    out = json.loads(capsys.readouterr().out)
    assert status == 0
    assert [m["motor"] for m in out["motors"]] == list(range(motors))
    assert all(m["answer"] == "ACK" and m["reported_active"] for m in out["motors"])
    assert rising_edges(log, motors) == [1] * motors
    # One at a time, in order.
    assert all(sum(1 for v in s.motors if v) <= 1 for s in log)
    order = [next(i for i, v in enumerate(s.motors) if v) for s in log if any(s.motors)]
    assert order == list(range(motors))


def test_belt_test_command_prints_a_table(capsys: pytest.CaptureFixture[str]) -> None:
    with spawn_emulator(motors=4) as emu:
        status = main(["belt", "test", "--port", emu.port, "--on-ms", "300", "--gap-ms", "10"])
    out = capsys.readouterr()
    assert status == 0
    assert "4/4 motors acknowledged and reported on" in out.out
    assert "motor 4/4: ACK" in out.err


def test_belt_test_command_without_a_belt_fails_cleanly(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["belt", "test", "--port", "/dev/no-such-wearaid-belt"]) == 1
    assert "'/dev/no-such-wearaid-belt' does not exist" in capsys.readouterr().err


def test_belt_emulate_command_serves_a_pty() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "wearaid", "belt", "emulate", "--motors", "5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert proc.stdout is not None
        device = proc.stdout.readline().strip()
        assert Path(device).exists()
        first = json.loads(proc.stdout.readline())
        assert first["motors"] == [0] * 5
        with BeltLink.open(device) as link:
            info = link.info
            assert info is not None and info.motor_count == 5
    finally:
        proc.terminate()
        proc.wait(5)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == 0
