"""docker-compose.yml, checked without a Docker engine: valid YAML, every service command is
a real entry point, every environment variable is one the service reads (and its value
passes the service's settings validation), ports and endpoints agree, and the router runs the
same authentication and access control as the embedded one, with each service's credentials
in its dictionary."""

from __future__ import annotations

import importlib
import json
import re
import tomllib
from pathlib import Path

import pytest
import yaml
import zenoh

from microvib.proto import credentials as cr
from microvib.proto.settings import LINK_ENV, LinkSettings, load_settings
from microvib.proto.transport import client_config
from microvib.router import DEFAULT_CONFIG
from tests.conftest import free_port

REPO = Path(__file__).resolve().parents[2]
COMPOSE = yaml.safe_load((REPO / "docker-compose.yml").read_text())
SCRIPTS = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
SETTINGS = {
    "controller": ("microvib.controller.shell.service", "ControllerSettings",
                   "MICROVIB_CONTROLLER_"),
    "plant": ("microvib.plant_sim.shell.service", "PlantSettings", "MICROVIB_PLANT_"),
    "daq": ("microvib.daq.shell.settings", "DaqSettings", "MICROVIB_DAQ_"),
    "ui": ("microvib.master_ui.shell.settings", "UiSettings", "MICROVIB_UI_"),
    "ads": ("microvib.ads.shell.settings", "AdsSettings", "MICROVIB_ADS_"),
}


def _env(name: str) -> dict[str, str]:
    return {k: str(v) for k, v in (COMPOSE["services"][name].get("environment") or {}).items()}


_VAR = re.compile(r"\$\{(\w+):-([^}]*)\}")


def _default(value: str) -> str:
    """A compose value with every ${VAR:-default} replaced by its default."""
    return _VAR.sub(lambda mt: mt.group(2), value)


def _mounts(name: str) -> dict[str, Path]:
    """Container path -> host path (defaults interpolated) of a service's volumes."""
    out = {}
    for v in COMPOSE["services"][name].get("volumes", []):
        host, container = _default(v).split(":")[:2]
        out[container] = (REPO / host).resolve()
    return out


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
    # as compose passes them: ${VAR:-default} interpolated (to its default here)
    settings = load_settings(model, None, prefix, environ={k: _default(v) for k, v in env.items()})
    assert settings.link.connect == [env["MICROVIB_CONNECT"]]
    assert settings.link.rig == env["MICROVIB_RIG"]


def test_endpoints_and_ports_agree() -> None:
    router = COMPOSE["services"]["router"]
    assert router["image"].startswith("eclipse/zenoh")
    command = router["command"]
    config_path = command[command.index("-c") + 1]
    listen = command[command.index("-l") + 1]
    host_dir = _mounts("router")[str(Path(config_path).parent)]
    assert (host_dir / Path(config_path).name).is_file()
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


def _router_cfg() -> dict[str, str]:
    """The router's --cfg KEY:VALUE overrides."""
    command = COMPOSE["services"]["router"]["command"]
    pairs = [command[i + 1] for i, a in enumerate(command) if a == "--cfg"]
    return dict(p.split(":", 1) for p in pairs)


def test_the_router_uses_the_shared_acl_and_a_mounted_dictionary() -> None:
    command = COMPOSE["services"]["router"]["command"]
    config = _mounts("router")["/config"] / Path(command[command.index("-c") + 1]).name
    assert config == DEFAULT_CONFIG.resolve()  # the very file the embedded router reads
    acl = json.loads(zenoh.Config.from_file(str(config)).get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    dictionary = json.loads(_router_cfg()["transport/auth/usrpwd/dictionary_file"])
    assert Path(dictionary).is_absolute()  # zenohd would resolve it against its cwd
    host = _mounts("router")[dictionary]
    assert host == cr.DEV_FILE.resolve()  # by default: the bundled development file
    assert "MICROVIB_LAB_CREDENTIALS" in _VAR.findall(
        " ".join(COMPOSE["services"]["router"]["volumes"]))[0]


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_each_service_authenticates_as_its_role(name: str) -> None:
    env = _env(name)
    assert env["MICROVIB_USER"] == name and name in cr.ROLES
    var, default = _VAR.fullmatch(env["MICROVIB_PASSWORD"]).groups()  # type: ignore[union-attr]
    assert var == f"MICROVIB_PASSWORD_{name.upper()}"  # what `microvib.credentials new` prints
    assert default == cr.read_file(cr.DEV_FILE)[name]
    assert "MICROVIB_CREDENTIALS_FILE" not in env  # it would win over user/password


def test_the_compose_router_config_admits_the_compose_services() -> None:
    """zenohd's config as compose builds it (host paths, a loopback port): each service's
    credentials open a session; a wrong password does not."""
    command = COMPOSE["services"]["router"]["command"]
    conf = zenoh.Config.from_file(str(_mounts("router")["/config"] /
                                      Path(command[command.index("-c") + 1]).name))
    for key, value in _router_cfg().items():
        value = json.loads(value)
        conf.insert_json5(key, json.dumps(str(_mounts("router")[value])))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    with zenoh.open(conf):
        for name in sorted(SETTINGS):
            env = _env(name)
            link = LinkSettings(connect=[endpoint], user=env["MICROVIB_USER"],
                                password=_default(env["MICROVIB_PASSWORD"]), open_timeout_s=5)
            zenoh.open(client_config(link)).close()
        bad = LinkSettings(connect=[endpoint], user="ui", password="wrong", open_timeout_s=1)
        with pytest.raises(zenoh.ZError):
            zenoh.open(client_config(bad))


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_production_in_env_makes_each_service_refuse_the_dev_passwords(name: str) -> None:
    """MICROVIB_PRODUCTION=1 in .env reaches every service, whose settings then refuse the
    development password compose falls back to."""
    from microvib.proto.settings import SettingsError

    module, cls, prefix = SETTINGS[name]
    model = getattr(importlib.import_module(module), cls)
    raw = _env(name)
    assert raw["MICROVIB_PRODUCTION"] == "${MICROVIB_PRODUCTION:-0}"
    env = {k: _default(v) for k, v in raw.items()} | {"MICROVIB_PRODUCTION": "1"}
    with pytest.raises(SettingsError, match="production mode refuses"):
        load_settings(model, None, prefix, environ=env)


def test_a_profile_without_the_simulated_plant() -> None:
    """`docker compose up` is the lab for an outside driver (no plant; the controller waits
    for one; the router reachable on the host's loopback); profile "sim" adds the plant."""
    services = COMPOSE["services"]
    assert services["plant"]["profiles"] == ["sim"]
    assert all("profiles" not in svc for name, svc in services.items() if name != "plant")
    assert not any("plant" in svc.get("depends_on", []) for svc in services.values())
    wait = float(_env("controller")["MICROVIB_CONTROLLER_PLANT_INFO_TIMEOUT_S"])
    assert wait >= 3600
    assert "127.0.0.1:7447:7447" in services["router"]["ports"]
