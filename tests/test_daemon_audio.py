"""``wearaid run`` with the sound card missing: the belt carries the warnings, the sink is retried.

Real simpleaudio on real ALSA: the run starts with ``ALSA_CONFIG_PATH`` naming a card that does
not exist, then the test rewrites that file to ALSA's ``file`` plugin (the sound card
"plugged in"), and reads back what the daemon played.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("simpleaudio")

REPO = Path(__file__).resolve().parent.parent
MISSING_CARD = "pcm.!default { type hw card 7 device 0 }\nctl.!default { type hw card 7 }\n"


def _file_plugin(capture: Path) -> str:
    return (
        "pcm.!default {\n  type plug\n  slave {\n    pcm {\n      type file\n"
        "      slave.pcm { type null }\n"
        f'      file "|cat >> {capture}"\n      format "raw"\n    }}\n'
        "    format S16_LE\n    rate 44100\n    channels 2\n  }\n}\n"
    )


def _jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def test_lost_audio_leaves_the_belt_in_charge_until_the_sink_is_back(tmp_path: Path) -> None:
    alsa = tmp_path / "asound.conf"
    alsa.write_text(MISSING_CARD, encoding="utf-8")
    capture = tmp_path / "capture.raw"
    config = tmp_path / "wearaid.yaml"
    config.write_text(
        f"extends: {REPO / 'config' / 'sim.yaml'}\n"
        "audio: {backend: simpleaudio, mix: sink}\n"
        "daemon: {audio_retry_initial_s: 0.3, audio_retry_max_s: 0.6}\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    log_path = tmp_path / "daemon.jsonl"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(tmp_path / "notify.sock"))
    sock.settimeout(0.05)
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify.sock"),
               ALSA_CONFIG_PATH=str(alsa))  # fmt: skip
    messages: list[str] = []
    with (tmp_path / "stderr.txt").open("wb") as stderr:
        proc = subprocess.Popen(
            [sys.executable, "-m", "wearaid", "run", "--config", str(config), "--scenario",
             "box_obstacle", "--out", str(out), "--log", str(log_path)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr, env=env,
        )  # fmt: skip

    def pump(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and proc.poll() is None:
            with contextlib.suppress(TimeoutError):
                messages.append(sock.recv(4096).decode())

    try:
        deadline = time.monotonic() + 60.0
        while not any("READY=1" in m for m in messages) and time.monotonic() < deadline:
            pump(0.1)
            assert proc.poll() is None, (tmp_path / "stderr.txt").read_text()
        # Belt alone while the hazard comes into range (the crate is within 4 m after ~1.5 s).
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline:
            pump(0.2)
            belt = _jsonl(out / "belt.jsonl")
            if any(any(e["motors"]) and e["motors"] != [102] * 8 for e in belt):
                break  # a hazard warning, not the "no sound" pattern
        t_plug = time.monotonic()
        alsa.write_text(_file_plugin(capture), encoding="utf-8")  # the sound card is back
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline:
            pump(0.2)
            if any(r["event"] == "audio_open" for r in _jsonl(log_path)):
                break
        pump(1.5)
        proc.send_signal(signal.SIGTERM)
        proc.wait(10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        sock.close()

    assert proc.returncode == 0, (tmp_path / "stderr.txt").read_text()[-2000:]
    ready = next(m for m in messages if "READY=1" in m)
    assert "degraded: audio offline" in ready
    log = _jsonl(log_path)
    offline = [r for r in log if r["event"] == "audio_offline"]
    assert offline and "simpleaudio" in offline[0]["error"]
    reopened = [r for r in log if r["event"] == "audio_open"]
    assert len(reopened) == 1 and reopened[0]["t_s"] > t_plug
    # the belt told the walker the sound was gone (every motor at daemon.audio_offline_
    # intensity 0.4 = 102/255), then warned of the crate while there was no sound
    belt = [e for e in _jsonl(out / "belt.jsonl") if e["t"] < reopened[0]["t_s"]]
    told = [i for i, e in enumerate(belt) if e["motors"] == [102] * 8]
    assert told, "no audio-offline pattern on the belt"
    assert any(any(e["motors"]) and e["motors"] != [102] * 8 for e in belt[told[0] :])
    events = _jsonl(out / "events.jsonl")
    status = [e["status"] for e in events if e["event"] == "status"]
    assert status[0] == "audio_offline"
    assert "audio_restored" in status and "system_ready" not in status
    cues = [e for e in events if e["event"] == "cue" and e["kind"] == "start"]
    assert cues and all(c["cue_t_s"] > t_plug for c in cues)  # nothing "played" before
    assert cues[0]["name"] == "audio_restored"
    assert any(c["name"] == "obstacle" for c in cues)
    raw = np.fromfile(capture, dtype="<i2")
    assert raw.size > 44100 // 10 and np.abs(raw).max() > 1000  # what reached ALSA is sound
