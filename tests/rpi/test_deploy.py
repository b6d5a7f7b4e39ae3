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
