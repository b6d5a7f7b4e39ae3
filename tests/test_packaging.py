"""A non-editable build (the Pi's install) carries the phone GUI, and the server finds it there."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from wheelarm.web.server import static_dir

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "wheelarm", "plugins", "static")


def gui_files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()}


def build_lib(tmp_path: Path) -> Path:
    """The package tree a wheel holds: setuptools' build_py on a copy of the checkout.

    build_py is the step of a wheel build that finds the packages and copies their data; it
    needs neither the ``wheel`` package nor a network (a real wheel build would).
    """
    src = tmp_path / "src"
    src.mkdir()
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info")
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, symlinks=True, ignore=skip)
        else:
            shutil.copy2(ROOT / name, src / name)
    out = tmp_path / "lib"
    setup = "from setuptools import setup; setup()"
    done = subprocess.run(
        [sys.executable, "-c", setup, "-q", "build_py", "--build-lib", str(out)],
        cwd=src,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return out


def test_the_built_package_carries_every_gui_file_and_serves_it(tmp_path: Path) -> None:
    lib = build_lib(tmp_path)
    packaged = lib / "wheelarm" / "web" / "static"
    assert packaged.is_dir() and not packaged.is_symlink()
    assert gui_files(packaged) == gui_files(ROOT / "static")
    assert (packaged / "index.html").read_bytes() == (ROOT / "static" / "index.html").read_bytes()
    # The built wheelarm, not the checkout's, answers where its GUI is (run away from the
    # checkout: python -c puts the working directory first on the path).
    probe = "import wheelarm.web.server as s; print(s.__file__); print(s.static_dir())"
    env = {**os.environ, "PYTHONPATH": str(lib)}
    done = subprocess.run(
        [sys.executable, "-c", probe],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    module_file, found = done.stdout.split()
    assert Path(module_file).is_relative_to(lib)
    assert Path(found) == packaged.resolve()


def test_the_checkout_serves_the_repository_static_folder() -> None:
    assert static_dir() == (ROOT / "static").resolve()
    assert (static_dir() / "index.html").is_file()
