"""The UI server's command path without Zenoh: a stub controller client records commands."""

import asyncio
import copy
import json

import pytest

from microvib.master_ui.shell.broadcast import Broadcaster, ClientQueue
from microvib.master_ui.shell.settings import UiSettings
from microvib.master_ui.shell.web import UiApp
from microvib.proto import messages as m
from tests.master_ui.helpers import TABLE5, diagonal_frf, plant_info


class StubClient:
    def __init__(self, refuse: str = "") -> None:
        self.commands: list[object] = []
        self.refuse = refuse

    def _reply(self, cmd: object) -> m.CmdReply:
        self.commands.append(cmd)
        if self.refuse and type(cmd).__name__ == self.refuse:
            return m.CmdReply(ok=False, state="IDLE", error="no",
                              field="spec.lines.0.freq_hz")
        return m.CmdReply(ok=True, state="IDENTIFYING")

    def load_test(self, spec_json: str) -> m.CmdReply:
        return self._reply(m.LoadTest(spec_json=spec_json))

    def identify(self, method: str) -> m.CmdReply:
        return self._reply(m.Identify(method=method))

    def start(self, iterations):
        return self._reply(m.Start(iterations=iterations))

    def abort(self, reason: str) -> m.CmdReply:
        return self._reply(m.Abort(reason=reason))

    def send(self, cmd: object) -> m.CmdReply:
        return self._reply(cmd)


class StubView:
    def __init__(self, client: StubClient, frf=True) -> None:
        self.client = client
        self.plant_info = plant_info()
        self.frf = diagonal_frf() if frf else None
        self.loaded_spec_json = ""


def _call(app: UiApp, name: str, body: dict) -> tuple[int, dict]:
    resp = app._command(name, body)
    return resp.status_code, json.loads(resp.body)


@pytest.fixture
def app_and_client(tmp_path):
    client = StubClient()
    app = UiApp(StubView(client), UiSettings(recordings_dir=str(tmp_path)))  # type: ignore[arg-type]
    return app, client


@pytest.mark.parametrize("edit, field, text", [
    (("lines", 0, "freq_hz", "0"), "lines.0.freq_hz", "greater than 0"),
    (("lines", 1, "x_mg", "abc"), "lines.1.x_mg", "valid number"),
    (("lines", 2, "rz_mrad_s2", "90000"), "lines.2.rz_mrad_s2", "predicted peak force"),
])
def test_invalid_editor_input_is_refused_and_nothing_is_sent(app_and_client, edit, field,
                                                             text):
    app, client = app_and_client
    spec = copy.deepcopy(TABLE5)
    key, i, f, value = edit
    spec[key][i][f] = value
    for name in ("load", "identify", "start"):
        status, body = _call(app, name, {"spec": spec})
        assert status == 422 and body["sent"] is False
        msgs = {x["field"]: x["message"] for x in body["issues"]}
        assert text in msgs[field]
    assert client.commands == []


def test_identify_loads_the_valid_spec_then_identifies(app_and_client):
    app, client = app_and_client
    status, body = _call(app, "identify", {"spec": TABLE5, "method": "multisine"})
    assert status == 200 and body["ok"]
    assert [type(c).__name__ for c in client.commands] == ["LoadTest", "Identify"]
    assert json.loads(client.commands[0].spec_json)["lines"][2]["freq_hz"] == 300.0
    assert client.commands[1].method == "multisine"
    # start with the same spec does not load it again
    status, body = _call(app, "start", {"spec": TABLE5, "iterations": 2})
    assert status == 200 and [type(c).__name__ for c in client.commands][2:] == ["Start"]
    assert client.commands[2].iterations == 2


def test_bad_arguments_are_refused_before_sending(app_and_client):
    app, client = app_and_client
    assert _call(app, "start", {"iterations": 99})[0] == 422
    assert _call(app, "identify", {"method": "guess"})[0] == 422
    assert client.commands == []


def test_controller_refusal_is_passed_on_with_its_field(tmp_path):
    client = StubClient(refuse="LoadTest")
    app = UiApp(StubView(client), UiSettings(recordings_dir=str(tmp_path)))  # type: ignore[arg-type]
    status, body = _call(app, "load", {"spec": TABLE5})
    assert status == 409 and body["field"] == "spec.lines.0.freq_hz" and body["sent"]


def test_simple_commands(app_and_client):
    app, client = app_and_client
    for name in ("stop", "abort", "reset", "estop"):
        assert _call(app, name, {})[0] == 200
    assert [type(c).__name__ for c in client.commands] == ["Stop", "Abort", "Reset", "EStop"]


def test_slow_client_loses_oldest_frames_and_never_blocks():
    async def run() -> tuple[list[str], int]:
        q = ClientQueue(maxsize=3)
        for i in range(10):
            q.offer(str(i))  # never awaits: the producer cannot be held up
        return [q.queue.get_nowait() for _ in range(q.queue.qsize())], q.dropped

    frames, dropped = asyncio.run(run())
    assert frames == ["7", "8", "9"] and dropped == 7


def test_frames_go_to_clients_by_window():
    async def run() -> tuple[str, str]:
        bus = Broadcaster(queue_size=2)
        a, b = ClientQueue(2), ClientQueue(2)
        b.window_s = 0.5
        bus.clients |= {a, b}
        bus.offer_by_view({(None, "auto"): {"w": None}, (0.5, "auto"): {"w": 0.5}})
        return a.queue.get_nowait(), b.queue.get_nowait()

    assert asyncio.run(run()) == ('{"w":null}', '{"w":0.5}')


def _request(method: str, headers: dict[str, str]):
    from starlette.requests import Request

    return Request({"type": "http", "method": method, "path": "/api/cmd/start",
                    "headers": [(k.encode(), v.encode()) for k, v in headers.items()]})


def test_commands_only_from_this_pages_origin_and_as_json():
    host = {"host": "127.0.0.1:8080"}
    json_ct = {"content-type": "application/json"}
    assert UiApp._foreign(_request("POST", {**host, **json_ct,
                                            "origin": "http://127.0.0.1:8080"})) == ""
    assert UiApp._foreign(_request("POST", {**host, **json_ct})) == ""  # curl, scripts
    assert "origin" in UiApp._foreign(_request("POST", {**host, **json_ct,
                                                        "origin": "http://evil.example"}))
    assert "JSON" in UiApp._foreign(_request("POST", {**host, "content-type": "text/plain"}))


def test_nan_in_a_frame_becomes_null_not_a_dead_stream():
    from microvib.master_ui.shell.broadcast import dumps

    assert dumps({"cond": float("nan"), "x": [1.0, float("inf")], "k": 3}) == \
        '{"cond":null,"x":[1.0,null],"k":3}'
