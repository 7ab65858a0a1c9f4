"""The belt over its serial link (firmware_bridge), and :func:`open_belt` from config."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

from firmware_bridge.link import BeltLink, LinkError, LinkSettings, LinkState
from firmware_bridge.protocol import MotorSetting, Status
from firmware_bridge.spawn import EmulatorError, EmulatorProcess, spawn_emulator
from wearaid.belt.base import BeltState, HapticBelt, PulseCommand
from wearaid.belt.config import EMULATOR_PORT, BeltConfig, BeltLinkConfig
from wearaid.errors import DeviceError

_FULL_SCALE = 255
_MS_PER_S = 1000.0
_MAX_MS = 0xFFFF


def link_settings(config: BeltLinkConfig) -> LinkSettings:
    """The link timing of ``belt.link``."""
    return LinkSettings(
        baudrate=config.baudrate,
        heartbeat_period_s=config.heartbeat_period_s,
        ack_timeout_s=config.ack_timeout_s,
        retries=config.retries,
        connect_timeout_s=config.connect_timeout_s,
        reconnect_initial_s=config.reconnect_initial_s,
        reconnect_max_s=config.reconnect_max_s,
    )


def to_wire_intensity(intensity: float) -> int:
    """A fraction of full drive (0..1] as the wire's 1..255."""
    return max(1, min(_FULL_SCALE, round(intensity * _FULL_SCALE)))


def _ms(seconds: float) -> int:
    return max(0, min(_MAX_MS, round(seconds * _MS_PER_S)))


class SerialBelt(HapticBelt):
    """A belt driven over :class:`firmware_bridge.link.BeltLink`.

    Parameters
    ----------
    link : an open link (this belt closes it)
    emulator : the emulator process behind the link, stopped on close (simulated mode)
    """

    def __init__(self, link: BeltLink, *, emulator: EmulatorProcess | None = None) -> None:
        info = link.info
        super().__init__(info.motor_count if info is not None else link.expected_motors or 0)
        self.link = link
        self.emulator = emulator

    @property
    def state(self) -> BeltState:
        return self.link.state

    def drive(self, commands: Sequence[PulseCommand]) -> None:
        """Send one SET for the motors turned off, one PATTERN per distinct (intensity, rhythm)."""
        groups: dict[tuple[int, int, int, int], list[int]] = {}
        off: list[MotorSetting] = []
        for cmd in commands:
            if not 0 <= cmd.motor < self.motor_count:
                raise ValueError(
                    f"PulseCommand.motor: expected 0..{self.motor_count - 1}, got {cmd.motor!r}"
                )
            if cmd.intensity == 0.0:
                off.append(MotorSetting(cmd.motor, 0, 0))
                continue
            key = (
                to_wire_intensity(cmd.intensity),
                max(1, _ms(cmd.on_s)),
                _ms(cmd.off_s),
                cmd.pulses,
            )
            groups.setdefault(key, []).append(cmd.motor)
        try:
            if off:
                self.link.set_motors(off)
            for (intensity, on_ms, off_ms, pulses), motors in groups.items():
                self.link.pattern(motors, intensity, on_ms, off_ms, pulses)
        except LinkError as exc:
            raise DeviceError(f"belt {self.link.url}: {exc}") from exc

    def set_motor(self, motor: int, intensity: float, duration_s: float = 0.0) -> None:
        """Hold one motor at ``intensity`` (0 = off) for ``duration_s`` (0: until changed)."""
        wire = 0 if intensity <= 0 else to_wire_intensity(intensity)
        try:
            self.link.set_motors([MotorSetting(motor, wire, _ms(duration_s))])
        except LinkError as exc:
            raise DeviceError(f"belt {self.link.url}: {exc}") from exc

    def stop_all(self) -> None:
        try:
            self.link.stop_all()
        except LinkError as exc:
            raise DeviceError(f"belt {self.link.url}: {exc}") from exc

    def status(self) -> Status:
        """Battery, faults and active motors as the belt reports them."""
        try:
            return self.link.status()
        except LinkError as exc:
            raise DeviceError(f"belt {self.link.url}: {exc}") from exc

    def _release(self) -> None:
        try:
            self.link.close()
        finally:
            if self.emulator is not None:
                self.emulator.stop()


def open_belt(
    config: BeltConfig,
    *,
    emulator_log: Path | None = None,
    on_state_change: Callable[[LinkState], None] | None = None,
) -> SerialBelt:
    """Open the belt that ``belt.port`` names; ``emulator`` starts the belt emulator on a pty.

    Parameters
    ----------
    config : the ``belt`` section
    emulator_log : with ``belt.port: emulator``, also write its motor-state JSON lines here
    on_state_change : called on the link thread with each new link state; must not block

    Raises
    ------
    DeviceError
        The device is missing, no belt answered, or it has another motor count than
        ``belt.motors``.
    """
    settings = link_settings(config.link)
    emulator: EmulatorProcess | None = None
    port = config.port
    if port == EMULATOR_PORT:
        try:
            emulator = spawn_emulator(motors=config.motors, log_path=emulator_log)
        except (EmulatorError, OSError) as exc:
            raise DeviceError(
                f"belt.port: {port!r}: the belt emulator did not start: {exc}"
            ) from exc
        port = emulator.port
    elif "://" not in port and not os.path.exists(port):
        raise DeviceError(
            f"belt.port: {port!r} does not exist (is the belt plugged in? for the simulated "
            f"belt say 'emulator')"
        )
    try:
        link = BeltLink.open(
            port, settings=settings, expected_motors=config.motors, on_state_change=on_state_change
        )
    except LinkError as exc:
        if emulator is not None:
            emulator.stop()
        raise DeviceError(f"belt.port: {config.port!r}: {exc}") from exc
    return SerialBelt(link, emulator=emulator)
