"""The Docker image's steps, reproduced without a Docker engine (none runs on the build machines).

The Dockerfile is read, not copied: its COPY sources build a context directory (minus what
.dockerignore drops), its RUN steps are replayed into a private root directory (``pip install .``
into a fresh virtual environment, the ``mkdir``/``cp``/``chown`` of the /etc/ni-mav and
/var/log/ni-mav layout), and its ENV is the environment the entry point then runs in, as an
unprivileged user (the image's ``USER``). A RUN step this file cannot replay fails the test, so a
changed Dockerfile cannot silently drift from what is tested here.

One install per test session (a module fixture, ~15-40 s: pip may use its cache).
"""

from __future__ import annotations

import fnmatch
import os
import pwd
import re
import shlex
import shutil
import stat
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest

from dockerfile_reader import dockerfile_instructions  # tests/integration/dockerfile_reader.py

from sitl.testing import running_sitl

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
MIN_PYTHON = (3, 11)
INSTALL_TIMEOUT_S = 900
RUN_S = 6.0  # `ni-mav run --duration`: connect, configure (~1 s), stream 1 s, engage, fly


# ------------------------------------------------------------------------ reading the Dockerfile


def dockerignore() -> Callable[[str, list[str]], set[str]]:
    """A :func:`shutil.copytree` ``ignore`` that drops what .dockerignore drops: patterns match
    paths relative to the context root; ``**/`` matches at any depth."""
    patterns = [p for p in (REPO / ".dockerignore").read_text().split() if not p.startswith("#")]

    def ignore(directory: str, names: list[str]) -> set[str]:
        relative = Path(directory).relative_to(REPO)
        dropped = set()
        for name in names:
            path = (relative / name).as_posix()
            for pattern in patterns:
                if fnmatch.fnmatchcase(path, pattern) or (
                        pattern.startswith("**/") and fnmatch.fnmatchcase(name, pattern[3:])):
                    dropped.add(name)
        return dropped

    return ignore


def extra_test_packages() -> list[str]:
    """The [test] extra's distribution names, from pyproject.toml."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    return [re.split(r"[<>=!~\[ ;]", spec)[0] for spec in project["optional-dependencies"]["test"]]


def main_packages() -> list[str]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    return [re.split(r"[<>=!~\[ ;]", spec)[0] for spec in project["dependencies"]]


# ------------------------------------------------------------------------ who runs the service
@dataclass(frozen=True)
class Account:
    """The unprivileged user the entry point runs as (``nobody`` when the tests run as root)."""

    uid: int
    gid: int
    prefix: tuple[str, ...]  # command prefix that switches to it

    @classmethod
    def unprivileged(cls) -> "Account":
        if os.geteuid() != 0:
            return cls(os.getuid(), os.getgid(), ())
        try:
            nobody = pwd.getpwnam("nobody")
            uid, gid = nobody.pw_uid, nobody.pw_gid
        except KeyError:
            uid = gid = 65534
        if shutil.which("setpriv"):
            return cls(uid, gid, ("setpriv", f"--reuid={uid}", f"--regid={gid}", "--clear-groups"))
        if shutil.which("runuser"):
            return cls(uid, gid, ("runuser", "-u", pwd.getpwuid(uid).pw_name, "--"))
        pytest.skip("running as root without setpriv or runuser: cannot drop privileges")


def reachable_by_everyone(path: Path) -> bool:
    """True when any user can execute ``path`` (o+x on it and on every directory above it)."""
    real = Path(os.path.realpath(path))
    return all(os.stat(p).st_mode & stat.S_IXOTH for p in [real, *real.parents])


def python_version(executable: str) -> tuple[int, int]:
    out = subprocess.run([executable, "-c", "import sys; print(*sys.version_info[:2])"],
                         capture_output=True, text=True, timeout=30).stdout.split()
    return (int(out[0]), int(out[1])) if len(out) == 2 else (0, 0)


def base_interpreter(account: Account) -> str:
    """A Python >= 3.11 for the venv that ``account`` can run (a venv links to its base)."""
    candidates = [getattr(sys, "_base_executable", sys.executable), "/usr/local/bin/python3",
                  "/usr/bin/python3"]
    for candidate in candidates:
        if not os.path.exists(candidate) or python_version(candidate) < MIN_PYTHON:
            continue
        if not account.prefix or reachable_by_everyone(Path(candidate)):
            return candidate
    pytest.skip(f"no Python >= 3.11 that uid {account.uid} may run (tried {candidates})")


# ------------------------------------------------------------------------ replaying the image
@dataclass
class Image:
    """The replayed image: a private root with /opt/ni-mav (context), a venv, /etc/ni-mav,
    /var/log/ni-mav and the service user's home, plus how to run commands in it."""

    root: Path
    account: Account
    env: dict = field(default_factory=dict)
    workdir: str = "/"
    steps: list[str] = field(default_factory=list)

    def path(self, absolute: str) -> Path:
        """Where an image path (``/etc/ni-mav/...``) lives under the root."""
        return self.root / absolute.lstrip("/")

    @property
    def venv(self) -> Path:
        return self.root / "venv"

    def run(self, *args, timeout: float = 120, env: dict | None = None) -> subprocess.CompletedProcess:
        """Run ``<venv>/bin/ARGS[0] ARGS[1:]`` as the unprivileged user, in the image's ENV."""
        command = [*self.account.prefix, str(self.venv / "bin" / args[0]), *map(str, args[1:])]
        return subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                              env=self.env if env is None else env, cwd=self.path(self.workdir))


def replay_run_step(image: Image, step: str, context: Path) -> None:
    """One ``&&``-separated command of a RUN instruction, inside the private root."""
    words = shlex.split(step)
    if words[:2] == ["pip", "install"]:
        assert words[2:] == ["."], f"the image installs {words[2:]}, expected the package alone"
        assert "[test]" not in step
        install(image, context)
    elif words[0] == "useradd":
        assert "--system" in words and "dialout" in " ".join(words)  # we run as nobody instead
    elif words[:2] == ["mkdir", "-p"]:
        for target in words[2:]:
            image.path(target).mkdir(parents=True, exist_ok=True)
    elif words[0] == "cp":
        source, target = context / words[-2], image.path(words[-1])
        if "-r" in words:
            shutil.copytree(source, target)
        else:
            shutil.copy2(source, target)
    elif words[0] == "chown":
        for target in words[2:]:
            os.chown(image.path(target), image.account.uid, image.account.gid)
    else:
        pytest.fail(f"test_deploy_install cannot replay the Dockerfile step {step!r}: teach it")
    image.steps.append(step)


def install(image: Image, context: Path) -> None:
    """``python -m venv`` + ``pip install CONTEXT`` (no extras), world-readable (umask 022).

    ``--no-compile`` is the replay's one liberty: byte-compiling scipy and numpy is 20 of the
    install's 33 s here and changes nothing the entry point does (without .pyc files Python
    compiles in memory at import).
    """
    python = base_interpreter(image.account)
    quiet = dict(capture_output=True, text=True, preexec_fn=lambda: os.umask(0o022))
    made = subprocess.run([python, "-m", "venv", str(image.venv)], timeout=120, **quiet)
    assert made.returncode == 0, made.stderr
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    pip = subprocess.run([str(image.venv / "bin" / "python"), "-m", "pip", "install", "--no-compile",
                          str(context)],
                         timeout=INSTALL_TIMEOUT_S, env=env, **quiet)
    assert pip.returncode == 0, pip.stdout[-3000:] + pip.stderr[-3000:]


def build_context(context: Path, copies: list[str]) -> None:
    """The COPY instructions (sources relative to the repository, destinations to WORKDIR)."""
    ignore = dockerignore()
    for arguments in copies:
        *sources, destination = shlex.split(arguments)
        into = context / destination
        for source in sources:
            origin = REPO / source
            if origin.is_dir():  # Docker copies a directory's contents into the destination
                shutil.copytree(origin, into, ignore=ignore, dirs_exist_ok=True)
            elif not ignore(str(origin.parent), [origin.name]):
                target = into / origin.name if destination.endswith("/") or len(sources) > 1 else into
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(origin, target)


def image_environment(image: Image, assignments: list[str]) -> dict:
    """A clean environment (no PYTHONPATH, nothing of the test run) plus the Dockerfile's ENV."""
    env = {"PATH": f"{image.venv / 'bin'}:/usr/local/bin:/usr/bin:/bin", "LANG": "C.UTF-8",
           "HOME": str(image.path("/var/lib/ni-mav"))}
    for arguments in assignments:
        for pair in shlex.split(arguments):
            key, _, value = pair.partition("=")
            env[key] = value
    return env


@pytest.fixture(scope="module")
def image():
    account = Account.unprivileged()
    root = Path(tempfile.mkdtemp(prefix="ni-mav-image-"))
    try:
        root.chmod(0o755)  # the unprivileged user must reach the venv and /etc/ni-mav
        built = Image(root=root, account=account)
        workdirs, copies, runs, envs = [], [], [], []
        for kind, arguments in dockerfile_instructions():
            {"WORKDIR": workdirs, "COPY": copies, "RUN": runs, "ENV": envs}.get(kind, []).append(arguments)
        assert workdirs, "the Dockerfile sets no WORKDIR"
        context = built.path(workdirs[0])
        context.mkdir(parents=True)
        build_context(context, copies)
        for arguments in runs:
            for step in arguments.split("&&"):
                replay_run_step(built, step.strip(), context)
        built.workdir = workdirs[-1]
        home = built.path(built.workdir)
        home.mkdir(parents=True, exist_ok=True)  # useradd --create-home
        os.chown(home, account.uid, account.gid)
        built.env = image_environment(built, envs)
        yield built
    finally:
        shutil.rmtree(root, ignore_errors=True)


# ============================================================================ the tests
def test_every_dockerfile_step_was_replayed(image):
    steps = " ; ".join(image.steps)
    for needed in ("pip install .", "mkdir -p", "cp ", "chown "):
        assert needed in steps, steps
    assert image.path("/etc/ni-mav/config.toml").is_file()
    assert image.path("/etc/ni-mav/airframes").is_dir()


def test_the_image_has_no_test_dependencies(image):
    for package in extra_test_packages():
        shown = image.run("python", "-m", "pip", "show", package)
        assert shown.returncode != 0, f"{package} is installed in the image: {shown.stdout}"
    for module in ("pytest", "mavsdk"):
        found = image.run("python", "-c", f"import importlib.util as u; print(u.find_spec({module!r}))")
        assert found.returncode == 0 and found.stdout.strip() == "None", found.stdout + found.stderr
    for package in main_packages():
        assert image.run("python", "-m", "pip", "show", package).returncode == 0, package


def test_the_installed_package_is_used_not_the_checkout(image):
    probe = image.run("python", "-c", "import ni_mav, sitl; from ni_mav.config import "
                      "default_config_path as d; print(ni_mav.__file__); print(sitl.__file__); "
                      "print(d(), d().is_file())")
    assert probe.returncode == 0, probe.stderr
    package, simulator, config = probe.stdout.splitlines()
    site = str(image.venv / "lib")
    assert package.startswith(site) and simulator.startswith(site), probe.stdout
    assert config.startswith(site) and config.endswith(" True"), "configs are package data"


def test_entry_points_run_as_an_unprivileged_user(image):
    for script in ("ni-mav", "ni-mav-sitl"):
        result = image.run(script, "--help")
        assert result.returncode == 0, result.stderr
        assert result.stdout.startswith(f"usage: {script}")
    whoami = image.run("python", "-c", "import os; print(os.geteuid())")
    assert int(whoami.stdout) == image.account.uid


def test_check_certifies_the_image_config(image):
    result = image.run("ni-mav", "check", image.path("/etc/ni-mav/config.toml"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert re.search(r"^verdict: CERTIFIED\b", result.stdout, re.MULTILINE), result.stdout


def test_jsbsim_is_not_required_where_it_has_no_wheel():
    # JSBSim publishes no linux/aarch64 wheel: a Raspberry Pi must not be asked to compile it.
    from packaging.requirements import Requirement

    raspberry_pi = {"platform_machine": "aarch64", "sys_platform": "linux", "platform_system": "Linux",
                    "python_version": "3.11", "python_full_version": "3.11.2"}
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    required = {Requirement(spec).name for spec in project["dependencies"]
                if Requirement(spec).marker is None or Requirement(spec).marker.evaluate(raspberry_pi)}
    assert "jsbsim" not in required and {"pymavlink", "numpy", "scipy"} <= required


def test_unprivileged_service_flies_the_sitl(image):
    """`ni-mav run` as the image runs it: unprivileged, ENV only, records in /var/log/ni-mav; and
    with jsbsim unimportable, as on a Raspberry Pi where it is not installed."""
    logs = image.path("/var/log/ni-mav")
    no_jsbsim = image.root / "no-jsbsim"
    no_jsbsim.mkdir(exist_ok=True)
    (no_jsbsim / "jsbsim.py").write_text("raise ImportError('jsbsim is not installed here')\n")
    env = dict(image.env, PYTHONPATH=str(no_jsbsim))
    blocked = image.run("python", "-c", "import jsbsim", env=env)
    assert blocked.returncode != 0 and "not installed here" in blocked.stderr
    with running_sitl() as vehicle:
        result = image.run("ni-mav", "run", image.path("/etc/ni-mav/config.toml"), "--connect",
                           vehicle.companion_url, "--duration", RUN_S, "--log-dir", logs,
                           timeout=RUN_S + 60, env=env)
    assert result.returncode == 0, result.stdout + result.stderr
    for transition in ("CONNECTING -> CONFIGURING", "CONFIGURING -> STANDBY", "STANDBY -> ACTIVE"):
        assert transition in result.stdout, result.stdout + result.stderr
    assert f"stopped: --duration {RUN_S:g} s reached" in result.stdout
    records = sorted(logs.glob("ni-mav-*"))
    assert {p.suffix for p in records} == {".tlog", ".csv"}, records
    assert all(p.stat().st_uid == image.account.uid and p.stat().st_size > 0 for p in records)
