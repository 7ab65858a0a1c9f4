"""deploy/: the systemd unit passes systemd's own checks; the scripts and udev rules hold up."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"
UNIT = DEPLOY / "wearaid.service"
INSTALLED_ENTRY = "/opt/wearaid/venv/bin/wearaid"

needs_analyze = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None,
    reason="systemd-analyze is not installed (Debian package systemd; scripts/setup installs it)",
)


def _unit_settings() -> dict[str, list[str]]:
    settings: dict[str, list[str]] = {}
    for line in UNIT.read_text(encoding="utf-8").splitlines():
        if "=" in line and not line.startswith(("#", "[")):
            key, value = line.split("=", 1)
            settings.setdefault(key.strip(), []).append(value.strip())
    return settings


@needs_analyze
def test_systemd_analyze_verify_passes(tmp_path: Path) -> None:
    # The unit names the installed entry point under /opt; here it is this environment's
    # `wearaid` script. Nothing else in the file is changed.
    entry = shutil.which("wearaid")
    if entry is None:
        pytest.skip("the wearaid entry point is not installed in this environment")
    text = UNIT.read_text(encoding="utf-8")
    assert INSTALLED_ENTRY in text
    unit = tmp_path / "wearaid.service"
    unit.write_text(text.replace(INSTALLED_ENTRY, entry), encoding="utf-8")
    result = subprocess.run(
        ["systemd-analyze", "verify", str(unit)],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert "wearaid.service" not in result.stderr, result.stderr  # no warnings about it


@needs_analyze
def test_security_exposure_is_at_most_4() -> None:
    result = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", str(UNIT)],
        capture_output=True, text=True, timeout=60, check=False,
        env=dict(os.environ, SYSTEMD_COLORS="0"),
    )  # fmt: skip
    match = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", result.stdout)
    assert match, result.stdout[-2000:] + result.stderr
    assert float(match.group(1)) <= 4.0, result.stdout


def test_unit_is_a_notify_service_with_watchdog_and_device_policy() -> None:
    s = _unit_settings()
    assert s["Type"] == ["notify"]
    assert s["Restart"] == ["on-failure"]
    assert float(s["WatchdogSec"][0]) > 0
    assert s["User"] == ["wearaid"]
    assert set(s["SupplementaryGroups"][0].split()) == {"audio", "dialout", "video"}
    assert s["ProtectSystem"] == ["strict"]
    assert s["NoNewPrivileges"] == ["yes"]
    assert s["DevicePolicy"] == ["closed"]
    allowed = {v.split()[0] for v in s["DeviceAllow"]}
    assert {"/dev/wearaid-belt", "/dev/wearaid-eyepiece", "char-alsa"} <= allowed
    assert s["ExecReload"] == ["/bin/kill -HUP $MAINPID"]
    # What the daemon reaches must not be hidden: /dev (PrivateDevices) nor the groups
    # (PrivateUsers maps them to nobody).
    assert s.get("PrivateDevices", ["no"]) == ["no"]
    assert s.get("PrivateUsers", ["no"]) == ["no"]


def test_udev_rules_name_the_belt_and_the_eyepiece() -> None:
    rules = [
        line for line in (DEPLOY / "99-wearaid.rules").read_text(encoding="utf-8").splitlines()
        if line.strip() and not line.startswith("#")
    ]  # fmt: skip
    assert len(rules) == 2
    belt, eyepiece = rules
    assert 'SUBSYSTEM=="tty"' in belt and 'SYMLINK+="wearaid-belt"' in belt
    assert 'GROUP="dialout"' in belt
    assert 'SUBSYSTEM=="video4linux"' in eyepiece and 'SYMLINK+="wearaid-eyepiece"' in eyepiece
    assert 'GROUP="video"' in eyepiece
    for rule in rules:  # every key is a match (==) or an assignment (=, +=)
        for clause in rule.split(", "):
            assert re.fullmatch(r'[A-Z]+(\{\w+\})?(==|\+=|=)"[^"]*"', clause), clause


@pytest.mark.parametrize("script", ["install.sh", "uninstall.sh"])
def test_scripts_parse_and_dry_run_changes_nothing(script: str, tmp_path: Path) -> None:
    path = DEPLOY / script
    assert os.access(path, os.X_OK)
    subprocess.run(["bash", "-n", str(path)], check=True, timeout=30)
    env = dict(os.environ, DRY_RUN="1", PREFIX=str(tmp_path / "opt"),
               ETC_DIR=str(tmp_path / "etc"), UNIT_DIR=str(tmp_path / "units"),
               RULES_DIR=str(tmp_path / "rules"))  # fmt: skip
    result = subprocess.run(
        ["bash", str(path)], capture_output=True, text=True, env=env, timeout=30, check=False
    )
    assert result.returncode == 0, result.stderr
    assert list(tmp_path.iterdir()) == []  # a dry run writes nothing
    steps = result.stderr
    if script == "install.sh":
        assert (
            "useradd --system" in steps or "usermod --append --groups audio,dialout,video" in steps
        )
        assert f"-m venv {tmp_path / 'opt'}/venv" in steps
        assert "systemctl enable wearaid.service" in steps
        assert f"{tmp_path / 'etc'}/wearaid.yaml" in steps
    else:
        assert f"rm -rf {tmp_path / 'opt'}" in steps
