"""docker-compose.yml, checked without a Docker engine: valid YAML, every service command is
a real entry point, every environment variable is one the service reads (and its value
passes the service's settings validation), ports and endpoints agree."""

from __future__ import annotations

import importlib
import tomllib
from pathlib import Path

import pytest
import yaml

from microvib.proto.settings import LINK_ENV, load_settings

REPO = Path(__file__).resolve().parents[2]
COMPOSE = yaml.safe_load((REPO / "docker-compose.yml").read_text())
SCRIPTS = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
SETTINGS = {
    "controller": ("microvib.controller.shell.service", "ControllerSettings",
                   "MICROVIB_CONTROLLER_"),
    "plant": ("microvib.plant_sim.shell.service", "PlantSettings", "MICROVIB_PLANT_"),
    "daq": ("microvib.daq.shell.settings", "DaqSettings", "MICROVIB_DAQ_"),
    "ui": ("microvib.master_ui.shell.settings", "UiSettings", "MICROVIB_UI_"),
}


def _env(name: str) -> dict[str, str]:
    return {k: str(v) for k, v in (COMPOSE["services"][name].get("environment") or {}).items()}


def test_services_present() -> None:
    assert set(COMPOSE["services"]) == {"router", *SETTINGS}


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_command_is_a_real_entry_point(name: str) -> None:
    command = COMPOSE["services"][name]["command"]
    assert command[0] in SCRIPTS, f"{name}: {command[0]} is not a declared script"
    module, func = SCRIPTS[command[0]].split(":")
    assert callable(getattr(importlib.import_module(module), func))


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_every_variable_is_read_and_valid(name: str) -> None:
    module, cls, prefix = SETTINGS[name]
    model = getattr(importlib.import_module(module), cls)
    env = _env(name)
    for var in env:
        if var in LINK_ENV.values():
            continue
        assert var.startswith(prefix), f"{name}: {var} is not one of its variables"
        field = var.removeprefix(prefix).lower()
        assert field in model.model_fields, f"{name}: {var} names no settings field"
    settings = load_settings(model, None, prefix, environ=env)
    assert settings.link.connect == [env["MICROVIB_CONNECT"]]
    assert settings.link.rig == env["MICROVIB_RIG"]


def test_endpoints_and_ports_agree() -> None:
    router = COMPOSE["services"]["router"]
    assert router["image"].startswith("eclipse/zenoh")
    command = router["command"]
    config_path = command[command.index("-c") + 1]
    listen = command[command.index("-l") + 1]
    mounts = dict(v.split(":")[:2][::-1] for v in router["volumes"])
    host_dir = mounts[str(Path(config_path).parent)]
    assert (REPO / host_dir / Path(config_path).name).is_file()
    port = listen.rsplit(":", 1)[1]
    for name in SETTINGS:
        assert _env(name)["MICROVIB_CONNECT"] == f"tcp/router:{port}"
        assert "router" in COMPOSE["services"][name]["depends_on"]
    ui = COMPOSE["services"]["ui"]
    published = ui["ports"][0].rsplit(":", 1)[1]
    assert published == _env("ui")["MICROVIB_UI_PORT"]
    assert _env("ui")["MICROVIB_UI_HOST"] == "0.0.0.0"  # reachable through the port mapping


def test_dockerfile_installs_the_project() -> None:
    text = (REPO / "Dockerfile").read_text()
    assert "pip install" in text and "COPY . /app" in text
