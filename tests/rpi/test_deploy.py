"""The Pi install: pip keeps the OS's numpy 1.x; the README's commands are what it installs."""

from __future__ import annotations

import re
import tomllib

from packaging.requirements import Requirement

from .conftest import ROOT

BOOKWORM_NUMPY = "1.24.2"  # python3-numpy of Raspberry Pi OS Bookworm, which picamera2 needs
INSTALL = ROOT / "deploy" / "install-pi.sh"
CONSTRAINTS = ROOT / "deploy" / "constraints-pi.txt"


def requirements(lines: list[str]) -> dict[str, Requirement]:
    reqs = [Requirement(line.split("#")[0]) for line in lines if line.split("#")[0].strip()]
    return {r.name.lower(): r for r in reqs}


def test_the_pi_constraints_keep_bookworm_numpy_and_fit_the_package() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    needed = requirements(project["dependencies"])
    pinned = requirements(CONSTRAINTS.read_text().splitlines())
    assert set(pinned) <= set(needed), "a constraint for a package wheelarm does not use"
    assert needed["numpy"].specifier.contains(BOOKWORM_NUMPY)
    assert pinned["numpy"].specifier.contains(BOOKWORM_NUMPY)
    assert not pinned["numpy"].specifier.contains("2.0.0")
    (opencv,) = pinned["opencv-python-headless"].specifier
    assert opencv.operator == "==" and needed["opencv-python-headless"].specifier.contains(
        opencv.version
    )
    # 4.12 and later declare numpy>=2: pip could then satisfy the pin only with numpy 2.
    assert tuple(int(p) for p in opencv.version.split(".")[:2]) <= (4, 11)


def test_the_install_script_installs_wheelarm_with_the_constraints() -> None:
    script = INSTALL.read_text()
    prefix = re.search(r"^PREFIX=(\S+)$", script, re.MULTILINE)
    assert prefix is not None
    installs = [
        line for line in script.splitlines() if re.search(r'pip" install .*"\$PREFIX/src"$', line)
    ]
    assert installs, "the script no longer installs wheelarm into the venv"
    for line in installs:
        assert '-c "$PREFIX/src/deploy/constraints-pi.txt"' in line, line
    # The script copies the whole checkout, constraints included, to $PREFIX/src.
    copy = re.search(r'^rsync (.*) "\$SRC/" "\$PREFIX/src/"$', script, re.MULTILINE)
    assert copy is not None and "deploy" not in copy.group(1)


def pi_section() -> str:
    readme = (ROOT / "README.md").read_text()
    start = readme.index("## Install on a Raspberry Pi")
    return readme[start : readme.index("\n## ", start + 1)]


def command_lines(markdown: str) -> list[str]:
    blocks = re.findall(r"^```\n(.*?)^```", markdown, re.MULTILINE | re.DOTALL)
    return [line.split("  #")[0].strip() for block in blocks for line in block.splitlines()]


def test_the_readme_runs_the_installed_wheelarm_with_the_service_stopped() -> None:
    script = INSTALL.read_text()
    prefix = re.search(r"^PREFIX=(\S+)$", script, re.MULTILINE)
    assert prefix is not None
    installed = f"{prefix.group(1)}/venv/bin/wheelarm"
    unit = (ROOT / "deploy" / "wheelarm.service").read_text()
    assert f"ExecStart={installed} run --config /etc/wheelarm/config.yaml" in unit
    assert "/etc/wheelarm/config.yaml" in script and "User=wheelarm" in unit

    lines = command_lines(pi_section())
    assert "sudo deploy/install-pi.sh" in lines
    # Outside the installed service, wheelarm runs from the venv it was put in: never bare.
    assert not [line for line in lines if line.startswith("wheelarm ")]
    devices = [line for line in lines if re.search(r"wheelarm (doctor|calibrate)", line)]
    assert {line.split(" --")[0].split(f"{installed} ")[1] for line in devices} == {
        "doctor",
        "calibrate joints",
        "calibrate camera",
        "calibrate finger",
    }
    for line in devices:
        assert line.startswith(f"sudo -u wheelarm {installed} "), line
        assert "--config /etc/wheelarm/config.yaml" in line, line
    # The service holds the camera and the serial port: stopped before, started after.
    stop, start = (
        lines.index("sudo systemctl stop wheelarm"),
        lines.index("sudo systemctl start wheelarm"),
    )
    assert all(stop < lines.index(line) < start for line in devices)
    for line in lines:
        if re.search(r"pip install (?!--upgrade pip)", line):
            assert "-c deploy/constraints-pi.txt" in line, line
