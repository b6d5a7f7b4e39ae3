"""Config loading: the default file is valid and documented; invalid files give exact messages."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from wheelarm.config import Config, load_config
from wheelarm.drivers import entry_points
from wheelarm.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = Path(__file__).resolve().parent / "configs"
INVALID = sorted(CONFIGS.glob("*.yaml"))


def fixture_overrides(path: Path) -> list[str]:
    """The ``# set: dotted.path=VALUE`` lines: a fixture's ``--set`` overrides."""
    lines = path.read_text().splitlines()
    return [line.removeprefix("# set: ") for line in lines if line.startswith("# set: ")]


def expected_messages(path: Path) -> list[str]:
    arms = ", ".join(sorted(entry_points("arm")))
    lines = path.read_text().splitlines()
    return [
        line.removeprefix("# expect: ").replace("CONFIG", str(path)).replace("INSTALLED_ARMS", arms)
        for line in lines
        if line.startswith("# expect: ")
    ]


def test_default_config_is_valid() -> None:
    config = load_config(ROOT / "config.yaml")
    assert len(config.robot.joints) == 5
    assert {config.drivers.camera.driver, config.drivers.arm.driver} == {"sim"}


def _leaf_paths(model: type, prefix: str = "") -> list[str]:
    paths = []
    for name, field in model.model_fields.items():  # type: ignore[attr-defined]
        ann = field.annotation
        if isinstance(ann, type) and hasattr(ann, "model_fields") and name != "robot":
            paths.extend(_leaf_paths(ann, f"{prefix}{name}."))
        else:
            paths.append(f"{prefix}{name}")
    return paths


def test_default_config_lists_and_comments_every_option() -> None:
    text = (ROOT / "config.yaml").read_text()
    data = yaml.safe_load(text)
    missing = []
    for dotted in _leaf_paths(Config):
        node = data
        for key in dotted.split("."):
            if not isinstance(node, dict) or key not in node:
                missing.append(dotted)
                break
            node = node[key]
    assert not missing, f"options not in config.yaml: {missing}"
    for line in text.splitlines():
        m = re.match(r"^\s+(\w+):\s+\S", line)
        if m and not line.lstrip().startswith("- ") and "{" not in line:
            assert "#" in line, f"option without a comment: {line.strip()}"


def test_default_config_values_match_model_defaults() -> None:
    """config.yaml documents the defaults: a section left out behaves the same."""
    data = yaml.safe_load((ROOT / "config.yaml").read_text())
    from_file = Config.model_validate(data)
    bare = Config.model_validate({"robot": data["robot"]})
    for section in ("camera_model", "vision", "control", "task", "web", "sim"):
        assert getattr(from_file, section) == getattr(bare, section), section


@pytest.mark.parametrize("path", INVALID, ids=[p.stem for p in INVALID])
def test_invalid_config_gives_exact_messages(path: Path) -> None:
    expected = expected_messages(path)
    assert expected, f"{path.name} has no '# expect:' lines"
    with pytest.raises(ConfigError) as info:
        load_config(path, fixture_overrides(path))
    assert info.value.messages == expected


def test_override_sets_nested_values_as_yaml() -> None:
    config = load_config(
        ROOT / "config.yaml",
        ["sim.seed=7", "control.rate_hz=100", "web.token=abc", "robot.joints.1.max_speed=0.5"],
    )
    assert config.sim.seed == 7
    assert config.control.rate_hz == 100.0
    assert config.web.token == "abc"
    assert config.robot.joints[1].max_speed == 0.5


def test_bad_override_is_reported_with_its_text() -> None:
    with pytest.raises(ConfigError) as info:
        load_config(ROOT / "config.yaml", ["web.port=-5", "control.nonsense=1", "novalue"])
    assert info.value.messages == [
        "--set novalue: expected dotted.path=VALUE",
    ]
    with pytest.raises(ConfigError) as info:
        load_config(ROOT / "config.yaml", ["web.port=-5", "control.nonsense=1"])
    assert info.value.messages == [
        "--set control.nonsense=1: control.nonsense: unknown key (got 1)",
        "--set web.port=-5: web.port: Input should be greater than or equal to 0 (got -5)",
    ]


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "nope.yaml")
    assert info.value.messages[0].startswith(f"{tmp_path / 'nope.yaml'}: cannot read config file")


def test_cli_exits_2_with_every_message_before_starting(tmp_path: Path) -> None:
    path = CONFIGS / "several_errors.yaml"
    proc = subprocess.run(
        [sys.executable, "-m", "wheelarm.cli", "run", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == expected_messages(path)
    assert "serving" not in proc.stdout


def test_errors_suggest_the_key_meant_and_name_no_internal_class() -> None:
    cases = {
        "web.portt=1": "web.portt: unknown key (did you mean 'port'?) (got 1)",
        "contrl.rate_hz=1": "contrl: unknown key (did you mean 'control'?)",
        "robot.joints.0.mx=1": "robot.joints.0.mx: unknown key (did you mean 'max'?)",
        "web.zzzzz=1": "web.zzzzz: unknown key (this section has: host, port,",
        "control=7": "control: should be a section of keys and values, not a single value",
    }
    for override, expected in cases.items():
        with pytest.raises(ConfigError) as info:
            load_config(ROOT / "config.yaml", [override])
        (message,) = info.value.messages
        assert message.startswith(f"--set {override}: {expected}"), message
        assert "Config" not in message and "Extra inputs" not in message, message
