"""``wearaid cues preview / demo / bank`` write what the walker would hear."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from wearaid.audio.wav_sink import read_wav
from wearaid.cli import main
from wearaid.hazards.types import HazardType


@pytest.mark.parametrize("kind", [t.value for t in HazardType])
def test_preview_writes_a_wav_for_every_hazard_type(
    kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / f"{kind}.wav"
    argv = ["cues", "preview", "--hazard", kind, "--bearing", "45", "--distance", "1.2"]
    assert main([*argv, "--out", str(out), "--seconds", "2.5"]) == 0
    stereo, rate = read_wav(out)
    assert rate == 44100
    assert stereo.shape[0] > 0.3 * rate
    rms = np.sqrt(np.mean(stereo.astype(np.float64) ** 2, axis=0))
    assert rms[1] > rms[0] > 0, "a hazard at +45 deg must be louder on the right"
    log = [json.loads(line) for line in out.with_suffix(".jsonl").read_text().splitlines()]
    starts = [r for r in log if r["event"] == "start"]
    assert starts[0]["key"].startswith(f"{kind}/L2/+45")
    assert f"{kind}/L2/+45" in capsys.readouterr().out


def test_preview_rejects_unknown_hazard(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["cues", "preview", "--hazard", "puddle", "--bearing", "0", "--distance", "1"]
    assert main([*argv, "--out", str(tmp_path / "x.wav")]) == 2
    assert "--hazard: expected one of step_up" in capsys.readouterr().err


def test_demo_tours_every_type_and_draws_both_channels(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo.wav"
    assert main(["cues", "demo", "--out", str(out), "--hold", "0.7", "--gap", "0.2"]) == 0
    table = capsys.readouterr().out
    rows = [line.split() for line in table.splitlines()[1:]]
    for kind in HazardType:
        assert sum(1 for r in rows if r[1] == kind.value) == 6  # 3 bearings x 2 distances
    stereo, rate = read_wav(out)
    assert stereo.shape[0] / rate > 8 * 6 * 0.7 * 0.9
    image = cv2.imread(str(out.with_suffix(".png")))
    assert image is not None and image.shape[1] == 1800
    # Both strips carry ink of their own colour (left blue, right red, BGR).
    top, bottom = image[20:240], image[240:460]
    assert np.count_nonzero((top[..., 0] > 150) & (top[..., 2] < 50)) > 1000
    assert np.count_nonzero((bottom[..., 2] > 150) & (bottom[..., 0] < 50)) > 1000
    keys = {
        json.loads(line).get("key", "").split("/")[0]
        for line in out.with_suffix(".jsonl").read_text().splitlines()
    }
    assert {t.value for t in HazardType} <= keys


def test_bank_reports_size(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["cues", "bank", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    # 8 hazard types x 13 bearing bins x 4 levels, plus phrases and 6 status cues.
    assert report["buffers"] >= 8 * 13 * 4 + 6
    assert report["bytes"] > 0 and report["clipped_samples"] == 0
