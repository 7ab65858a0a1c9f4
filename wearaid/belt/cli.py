"""``wearaid belt test`` (pulse each motor, report what the belt acknowledged) and
``wearaid belt emulate`` (run the belt emulator on a pty)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass

from firmware_bridge import emulator
from firmware_bridge.link import BeltLink, LinkError, NackError
from firmware_bridge.protocol import MotorSetting
from wearaid.errors import DeviceError

_MS_PER_S = 1000.0


@dataclass(frozen=True)
class MotorCheck:
    """What the belt said when one motor was pulsed.

    Attributes
    ----------
    motor : index
    answer : ``ACK``, ``NACK <code>`` or ``no answer``
    round_trip_ms : from sending the SET to its answer
    reported_active : the belt's STATUS listed the motor as on during the pulse
    """

    motor: int
    answer: str
    round_trip_ms: float | None
    reported_active: bool

    @property
    def ok(self) -> bool:
        """Acknowledged and reported on."""
        return self.answer == "ACK" and self.reported_active


def check_motors(
    link: BeltLink, motor_count: int, *, intensity: int, on_ms: int, gap_ms: int
) -> list[MotorCheck]:
    """Pulse each motor in turn (a firmware-timed SET), ask STATUS during the pulse."""
    results = []
    link.stop_all()
    for motor in range(motor_count):
        started = time.monotonic()
        answer, rtt, active = "ACK", None, False
        try:
            link.set_motors([MotorSetting(motor, intensity, on_ms)])
            rtt = (time.monotonic() - started) * _MS_PER_S
            active = bool(link.status().active_mask >> motor & 1)
            asked_after_ms = (time.monotonic() - started) * _MS_PER_S
            if not active and asked_after_ms >= on_ms:
                print(
                    f"motor {motor}: STATUS answered {asked_after_ms:.0f} ms after the SET, "
                    f"after the {on_ms} ms pulse had ended: use a longer --on-ms",
                    file=sys.stderr,
                )
        except NackError as exc:
            answer = f"NACK {exc.code.name}"
        except LinkError as exc:
            answer = "no answer"
            print(f"motor {motor}: {exc}", file=sys.stderr)
        results.append(MotorCheck(motor, answer, rtt, active))
        rtt_text = f"{rtt:.1f} ms" if rtt is not None else "-"
        print(
            f"motor {motor + 1}/{motor_count}: {answer}, {rtt_text}, "
            f"{'on' if active else 'not reported on'}",
            file=sys.stderr,
        )
        # Let the firmware end the pulse before the next one, so each motor is felt alone.
        left = started + (on_ms + gap_ms) / _MS_PER_S - time.monotonic()
        if left > 0:
            time.sleep(left)
    return results


def _table(results: list[MotorCheck]) -> str:
    lines = [f"{'motor':>5}  {'answer':<22} {'round trip':>10}  reported on"]
    for r in results:
        rtt = f"{r.round_trip_ms:.1f} ms" if r.round_trip_ms is not None else "-"
        lines.append(
            f"{r.motor:>5}  {r.answer:<22} {rtt:>10}  {'yes' if r.reported_active else 'no'}"
        )
    good = sum(r.ok for r in results)
    lines.append(f"{good}/{len(results)} motors acknowledged and reported on")
    return "\n".join(lines)


def _belt_test(args: argparse.Namespace) -> int:
    if "://" not in args.port and not os.path.exists(args.port):
        raise DeviceError(f"--port: {args.port!r} does not exist (is the belt plugged in?)")
    try:
        link = BeltLink.open(args.port, expected_motors=args.motors)
    except LinkError as exc:
        raise DeviceError(f"--port: {exc}") from exc
    with link:
        info = link.info
        if info is None:
            raise DeviceError(f"--port: {args.port!r}: the belt link was lost at once")
        print(
            f"{args.port}: {info.firmware_id!r}, protocol {info.version}, "
            f"{info.motor_count} motors",
            file=sys.stderr,
        )
        results = check_motors(
            link, info.motor_count, intensity=args.intensity, on_ms=args.on_ms, gap_ms=args.gap_ms
        )
        status = link.status()
    if args.json:
        print(
            json.dumps(
                {
                    "port": args.port,
                    "firmware": asdict(info),
                    "battery_mv": status.battery_mv,
                    "battery_percent": status.battery_percent,
                    "motors": [asdict(r) | {"ok": r.ok} for r in results],
                },
                indent=2,
            )
        )
    else:
        print(_table(results))
    return 0 if all(r.ok for r in results) else 1


def _belt_emulate(args: argparse.Namespace) -> int:
    return emulator.run_from_args(args)


def _intensity(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"expected an integer 1..255, got {text!r}")
    return value


def _duration_ms(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected an integer 1..65535 ms, got {text!r}")
    return value


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``wearaid belt`` and its sub-commands."""
    belt = sub.add_parser("belt", help="the haptic belt: check one, or emulate one")
    belt_sub = belt.add_subparsers(dest="belt_command", required=True)
    test = belt_sub.add_parser(
        "test", help="pulse each motor in turn and report what the belt acknowledged"
    )
    test.add_argument("--port", required=True, help="pyserial URL or device path of the belt")
    test.add_argument(
        "--motors", type=int, default=None, help="expected motor count (default: as reported)"
    )
    test.add_argument("--json", action="store_true", help="print the results as JSON")
    test.add_argument("--intensity", type=_intensity, default=200, help="pulse intensity, 1..255")
    test.add_argument("--on-ms", type=_duration_ms, default=300, help="pulse length in ms")
    test.add_argument("--gap-ms", type=int, default=150, help="pause between motors in ms")
    test.set_defaults(func=_belt_test)
    emulate = belt_sub.add_parser(
        "emulate",
        help="run the belt emulator on a pty (prints its path, then motor states as JSON)",
    )
    emulator.add_arguments(emulate)
    emulate.set_defaults(func=_belt_emulate)
