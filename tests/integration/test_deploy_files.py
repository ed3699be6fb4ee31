"""The deployment files: the systemd unit's required directives and the Dockerfile's shape.

The steps the Docker image runs are reproduced for real in test_deploy_install.py (no Docker
engine runs on the build machines).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dockerfile_reader import dockerfile_instructions  # tests/integration/dockerfile_reader.py

REPO = Path(__file__).resolve().parents[2]
UNIT = REPO / "configs" / "systemd" / "ni-mav.service"


def unit_directives(path: Path) -> dict[str, dict[str, list[str]]]:
    """Parse a systemd unit into {section: {key: [values...]}} (keys may repeat)."""
    sections: dict[str, dict[str, list[str]]] = {}
    current = None
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        key, _, value = line.partition("=")
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


@pytest.mark.parametrize("key, expected", [
    ("Type", "notify"),
    ("Restart", "on-failure"),
    ("User", "ni-mav"),
    ("SupplementaryGroups", "dialout"),
    ("NoNewPrivileges", "yes"),
    ("ProtectSystem", "strict"),
    ("ProtectHome", "yes"),
    ("PrivateTmp", "yes"),
    ("CPUSchedulingPolicy", "fifo"),
    ("CPUSchedulingResetOnFork", "yes"),
    ("LimitMEMLOCK", "infinity"),
])
def test_unit_has_required_directive(key, expected):
    service = unit_directives(UNIT)["Service"]
    assert service.get(key) == [expected]


def test_unit_watchdog_and_paths():
    service = unit_directives(UNIT)["Service"]
    watchdog = service["WatchdogSec"][0]
    assert re.fullmatch(r"\d+(\.\d+)?(ms|s)?", watchdog), watchdog
    assert "/var/log/ni-mav" in service["ReadWritePaths"][0].split()
    exec_start = service["ExecStart"][0].split()
    assert exec_start[1:3] == ["run", "/etc/ni-mav/config.toml"]
    assert exec_start[0].endswith("/ni-mav")


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_unit_passes_systemd_analyze_verify(tmp_path):
    # verify insists that ExecStart exists: point it at this environment's ni-mav.
    ni_mav = Path(sys.executable).with_name("ni-mav")
    assert ni_mav.exists(), "the ni-mav console script must be installed next to the interpreter"
    text = UNIT.read_text().replace("/opt/ni-mav/venv/bin/ni-mav", str(ni_mav))
    unit = tmp_path / "ni-mav.service"
    unit.write_text(text)
    result = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True)
    complaints = [line for line in (result.stdout + result.stderr).splitlines()
                  if "ni-mav.service" in line]
    assert result.returncode == 0 and not complaints, result.stdout + result.stderr


def test_dockerfile_shape():
    instructions = dockerfile_instructions()
    first = instructions[0]
    assert first[0] == "FROM" and re.fullmatch(r"python:3\.11-slim(@sha256:\w+)?", first[1])
    by_kind: dict[str, list[str]] = {}
    for kind, args in instructions:
        by_kind.setdefault(kind, []).append(args)
    assert json.loads(by_kind["ENTRYPOINT"][-1]) == ["ni-mav"]
    assert json.loads(by_kind["CMD"][-1]) == ["run", "/etc/ni-mav/config.toml"]
    user = by_kind["USER"][-1]
    assert user not in ("root", "0")
    runs = " ".join(by_kind["RUN"])
    assert "pip install ." in runs and "[test]" not in runs, "the image installs without test deps"
    assert "--groups dialout" in runs, "the service user must be in dialout for serial"


def test_dockerignore_excludes_local_state():
    ignored = (REPO / ".dockerignore").read_text().split()
    for entry in (".git", ".venv", "tests"):
        assert entry in ignored
