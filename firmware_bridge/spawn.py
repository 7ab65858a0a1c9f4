"""Run the belt emulator as a subprocess: for tests and for wearaid's simulated mode.

The emulator's pty path changes every time it starts, as a USB device's node may on
re-plugging; the spawner therefore asks it to keep a *stable symlink* (like a udev rule's
``/dev/wearaid-belt``) and hands that path to the host, which reopens the same name when it
reconnects. :meth:`EmulatorProcess.kill` is the cable pulled out, :meth:`EmulatorProcess.start`
the cable plugged back in.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Self

#: How long a starting emulator may take to print its device path.
START_TIMEOUT_S = 10.0
#: How long a stopping emulator may take to exit after SIGTERM before it is killed.
STOP_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class MotorState:
    """One line of the emulator's log: the motors' intensities from time ``t``.

    Attributes
    ----------
    t : ``time.monotonic()`` seconds, in the emulator process (the clock is system-wide)
    motors : intensity 0..255 per motor
    """

    t: float
    motors: tuple[int, ...]


class EmulatorError(RuntimeError):
    """The emulator subprocess did not start or stopped unexpectedly."""


class EmulatorProcess:
    """A belt emulator subprocess and its motor-state log (see :func:`spawn_emulator`)."""

    def __init__(
        self,
        *,
        motors: int = 8,
        log_path: Path | None = None,
        extra_args: Sequence[str] = (),
        link_path: Path | None = None,
    ) -> None:
        self.motors = motors
        self.extra_args = tuple(extra_args)
        self._log_path = log_path
        self._own_dir: Path | None = None
        if link_path is None:
            self._own_dir = Path(tempfile.mkdtemp(prefix="wearaid-belt-"))
            link_path = self._own_dir / "belt"
        self._link = link_path
        self._stderr_path = self._link.with_name(self._link.name + ".stderr")
        self._proc: subprocess.Popen[str] | None = None
        self._reader: threading.Thread | None = None
        self._stderr_file: IO[str] | None = None
        self._log: list[MotorState] = []
        self._changed = threading.Condition()
        self._device: str | None = None
        self._closed = False
        if log_path is not None:
            log_path.write_text("", encoding="utf-8")

    # -- the public face ------------------------------------------------------------------

    @property
    def port(self) -> str:
        """The stable path the host opens (a symlink to the current pty)."""
        return str(self._link)

    @property
    def device(self) -> str | None:
        """The current pty device path, or None while unplugged."""
        return self._device

    @property
    def running(self) -> bool:
        """Whether the emulator process is alive."""
        return self._proc is not None and self._proc.poll() is None

    @property
    def log(self) -> list[MotorState]:
        """Every motor state logged so far, across restarts (a copy)."""
        with self._changed:
            return list(self._log)

    @property
    def stderr_text(self) -> str:
        """The emulator's event lines (HELLO, fail-safe, rejected frames) so far."""
        try:
            return self._stderr_path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return ""

    def wait_for(
        self, predicate: Callable[[MotorState], bool], timeout_s: float, *, after: int = 0
    ) -> MotorState | None:
        """Block until a log entry from index ``after`` on satisfies ``predicate``.

        Returns the entry, or None after ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                for state in self._log[after:]:
                    if predicate(state):
                        return state
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._changed.wait(left)

    def start(self) -> None:
        """Start (or plug back in) the emulator; return once its pty is ready."""
        if self._closed:
            raise EmulatorError("start: this emulator was stopped for good")
        if self.running:
            raise EmulatorError("start: the emulator is already running")
        self._join_reader()
        cmd = [
            sys.executable,
            "-m",
            "firmware_bridge.emulator",
            "--pty",
            "--motors",
            str(self.motors),
            "--link",
            str(self._link),
            *self.extra_args,
        ]
        self._stderr_file = self._stderr_path.open("a", encoding="utf-8")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr_file,
            text=True,
            env=env,
        )
        self._proc = proc
        ready = threading.Event()
        self._reader = threading.Thread(
            target=self._read_stdout, args=(proc, ready), name="belt-emulator-log", daemon=True
        )
        self._reader.start()
        if not ready.wait(START_TIMEOUT_S) or self._device is None:
            self.kill()
            raise EmulatorError(
                f"emulator did not print its pty path within {START_TIMEOUT_S} s: "
                f"{self.stderr_text[-500:]!r}"
            )

    def kill(self) -> None:
        """Unplug: SIGKILL the emulator (no clean shutdown) and remove the stable link."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.send_signal(signal.SIGKILL)
        self._reap()
        # A dead pty's number may be reused by another program: never leave a link to it.
        with contextlib.suppress(FileNotFoundError):
            self._link.unlink()

    def terminate(self) -> None:
        """Unplug cleanly: SIGTERM (the emulator logs motors off and closes its pty), reap it.

        Unlike :meth:`stop`, the emulator may be started again.
        """
        if self._proc is not None and self._proc.poll() is None:
            self._proc.send_signal(signal.SIGTERM)
            try:
                self._proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self._proc.kill()
        self._reap()
        with contextlib.suppress(FileNotFoundError):
            self._link.unlink()

    def stop(self) -> None:
        """Stop the emulator cleanly (it logs motors off), reap it and join the log reader."""
        if self._closed:
            return
        self._closed = True
        if self._proc is not None and self._proc.poll() is None:
            self._proc.send_signal(signal.SIGTERM)
            try:
                self._proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self._proc.kill()
        self._reap()
        with contextlib.suppress(FileNotFoundError):
            self._link.unlink()
        if self._own_dir is not None:
            shutil.rmtree(self._own_dir, ignore_errors=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # -- internals ------------------------------------------------------------------------

    def _reap(self) -> None:
        if self._proc is not None:
            self._proc.wait()
        self._join_reader()
        if self._proc is not None and self._proc.stdout is not None:
            self._proc.stdout.close()
        if self._stderr_file is not None:
            self._stderr_file.close()
            self._stderr_file = None
        self._proc = None
        self._device = None

    def _join_reader(self) -> None:
        if self._reader is not None:
            self._reader.join()
            self._reader = None

    def _read_stdout(self, proc: subprocess.Popen[str], ready: threading.Event) -> None:
        if proc.stdout is None:
            ready.set()
            return
        first = proc.stdout.readline().strip()
        self._device = first or None
        ready.set()
        sink = self._log_path.open("a", encoding="utf-8") if self._log_path else None
        try:
            for line in proc.stdout:
                try:
                    entry = json.loads(line)
                    state = MotorState(float(entry["t"]), tuple(int(m) for m in entry["motors"]))
                except (ValueError, KeyError, TypeError):
                    continue
                if sink is not None:
                    sink.write(line)
                    sink.flush()
                with self._changed:
                    self._log.append(state)
                    self._changed.notify_all()
        finally:
            if sink is not None:
                sink.close()


def spawn_emulator(
    *,
    motors: int = 8,
    log_path: Path | None = None,
    extra_args: Sequence[str] = (),
    link_path: Path | None = None,
) -> EmulatorProcess:
    """Start ``python -m firmware_bridge.emulator --pty`` and return it once its pty is ready.

    Parameters
    ----------
    motors : motors of the emulated belt
    log_path : also append the motor-state JSON lines to this file
    extra_args : more emulator options (fault injection: ``--drop 0.2``, ``--delay-ms 50`` ...)
    link_path : the stable symlink the host opens (default: in a private temporary folder)
    """
    emulator = EmulatorProcess(
        motors=motors, log_path=log_path, extra_args=extra_args, link_path=link_path
    )
    emulator.start()
    return emulator
