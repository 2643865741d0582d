"""The UI server's command path without Zenoh: a stub controller client records commands."""

import asyncio
import copy
import json

import pytest

from microvib.master_ui.shell.broadcast import Broadcaster, ClientQueue
from microvib.master_ui.shell.settings import UiSettings
from microvib.master_ui.shell.station import parse_upload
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
    status, body = _call(app, "load", {"spec": spec})
    assert status == 422 and body["sent"] is False
    msgs = {x["field"]: x["message"] for x in body["issues"]}
    assert text in msgs[field]
    assert client.commands == []


def test_identify_and_start_act_on_the_loaded_test_never_on_a_sent_spec(app_and_client):
    app, client = app_and_client
    status, body = _call(app, "load", {"spec": TABLE5})
    assert status == 200 and body["ok"]
    assert json.loads(client.commands[0].spec_json)["lines"][2]["freq_hz"] == 300.0
    for name in ("identify", "start"):  # a spec with them is refused, nothing sent
        status, body = _call(app, name, {"spec": TABLE5})
        assert status == 422 and body["field"] == "spec" and "loaded" in body["error"]
    assert len(client.commands) == 1
    assert _call(app, "identify", {"method": "multisine"})[0] == 200
    assert _call(app, "start", {"iterations": 2})[0] == 200
    assert [type(c).__name__ for c in client.commands] == ["LoadTest", "Identify", "Start"]
    assert client.commands[1].method == "multisine" and client.commands[2].iterations == 2


def test_every_problem_of_the_draft_at_once_each_naming_its_field(app_and_client):
    """Five faults of different layers (field values, a cross-field band rule, the rig's
    band): all five come back from one Load, none of them sent."""
    app, client = app_and_client
    spec = copy.deepcopy(TABLE5)
    spec["lines"][0]["freq_hz"] = "0"
    spec["lines"][1]["x_mg"] = "abc"
    spec["dwell_s"] = "-1"
    spec["alarm_pct"], spec["abort_pct"] = "40", "10"
    spec["lines"][2]["freq_hz"] = "4000"
    status, body = _call(app, "load", {"spec": spec})
    assert status == 422 and client.commands == []
    fields = [x["field"] for x in body["issues"]]
    assert sorted(fields) == sorted(["lines.0.freq_hz", "lines.1.x_mg", "dwell_s",
                                     "abort_pct", "lines.2.freq_hz"]), body["issues"]
    assert "band" in body["issues"][fields.index("lines.2.freq_hz")]["message"]


def test_bad_arguments_are_refused_before_sending(app_and_client):
    app, client = app_and_client
    assert _call(app, "start", {"iterations": 99})[0] == 422
    assert _call(app, "identify", {"method": "guess"})[0] == 422
    assert client.commands == []


def test_one_station_holds_control_and_take_over_is_logged(app_and_client):
    app, _ = app_and_client
    notes: list[str] = []
    app.control._note = lambda kind, msg: notes.append(f"{kind}: {msg}")
    assert app.control.why_not("tab-aaaa1111") == ""  # a free lab: the first takes it
    assert app.control.why_not("tab-aaaa1111") == ""
    why = app.control.why_not("tab-bbbb2222")
    assert "tab-aaaa holds control" in why
    assert "no station id" in app.control.why_not("")
    assert app.control.take("tab-bbbb2222") == "tab-aaaa1111"
    assert app.control.why_not("tab-bbbb2222") == "" and app.control.why_not("tab-aaaa1111")
    assert notes == ["control_taken: station tab-aaaa took control (lab was free)",
                     "control_taken: station tab-bbbb took control from station tab-aaaa"]


def test_profiles_round_trip_through_toml(app_and_client, tmp_path):
    app, _ = app_and_client
    status, reply = app.profiles.save({**TABLE5, "name": "my-table5"})
    assert status == 200 and reply["path"].endswith("profiles/my-table5.toml")
    listed = app.profiles.listing()
    assert list(listed) == ["my-table5"]
    assert listed["my-table5"][0]["lines"][2]["freq_hz"] == 300.0
    status, bad = app.profiles.save({**TABLE5, "name": "a b", "dwell_s": -1})
    assert status == 422 and {i["field"] for i in bad["issues"]} == {"name", "dwell_s"}


SWEEP = {"mode": "sweep", "name": "my-sweep", "start_hz": 20.0, "end_hz": 40.0,
         "spacing": "lin", "rate_hz_s": 2.0, "direction": "up-down", "refine_frf": True,
         "identification": {"method": "multisine", "level": 0.1},
         "profile": [{"axis": "z", "breakpoints": [{"freq_hz": 20.0, "amp": 1.0},
                                                   {"freq_hz": 30.0, "amp": 2.0}],
                      "interpolation": "step", "phase_deg": 30.0}],
         "notching": {"leg_force_n": [{"freq_hz": 20.0, "amp": 5.0}],
                      "response": [{"channel": "x", "limit": [{"freq_hz": 20.0,
                                                               "amp": 3.0}]}]}}


def test_a_sweep_profile_saves_lists_downloads_and_uploads(app_and_client):
    """Every field of a sweep survives the TOML profile; a bad nested field is named."""
    from microvib.proto.sweepspec import parse_any
    app, _ = app_and_client
    status, reply = app.profiles.save(SWEEP)
    assert status == 200, reply
    listed = app.profiles.listing()["my-sweep"]
    assert listed == [parse_any(SWEEP).model_dump(mode="json")]
    text, issues = app.profiles.toml_of(SWEEP)
    assert text is not None and issues == []
    status, up = parse_upload(text)
    assert status == 200 and up["specs"] == listed
    bad = copy.deepcopy(SWEEP)
    bad["profile"][0]["breakpoints"][1]["amp"] = "-1"
    status, reply = app.profiles.save(bad)
    assert status == 422 and [i["field"] for i in reply["issues"]] == [
        "profile.0.breakpoints.1.amp"]


def test_the_sweep_presets_are_offered_to_the_editor(app_and_client):
    app, _ = app_and_client
    presets = json.loads(asyncio.run(app.presets(None)).body)  # type: ignore[arg-type]
    assert [s["name"] for s in presets["sweep-5-300-log"]] == ["sweep-x", "sweep-y",
                                                               "sweep-z"]
    (six,) = presets["sweep-6axis"]
    assert six["mode"] == "sweep" and [p["axis"] for p in six["profile"]] == [
        "x", "y", "z", "rx", "ry", "rz"]


def test_a_sweep_loads_through_the_same_command_path(app_and_client):
    app, client = app_and_client
    status, body = _call(app, "load", {"spec": SWEEP})
    assert status == 200 and body["ok"], body
    assert json.loads(client.commands[-1].spec_json)["mode"] == "sweep"
    n = len(client.commands)
    bad = {**SWEEP, "end_hz": "400"}
    status, body = _call(app, "load", {"spec": bad})
    assert status == 422 and not body["sent"] and len(client.commands) == n
    assert [i["field"] for i in body["issues"]] == ["end_hz"]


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


def _ui() -> UiApp:
    return UiApp(StubView(StubClient()), UiSettings())  # type: ignore[arg-type]


def test_commands_only_from_this_pages_origin_and_as_json():
    host = {"host": "127.0.0.1:8080"}
    json_ct = {"content-type": "application/json"}
    assert _ui()._foreign(_request("POST", {**host, **json_ct,
                                            "origin": "http://127.0.0.1:8080"})) == ""
    assert _ui()._foreign(_request("POST", {**host, **json_ct})) == ""  # curl, scripts
    assert "origin" in _ui()._foreign(_request("POST", {**host, **json_ct,
                                                        "origin": "http://evil.example"}))
    assert "JSON" in _ui()._foreign(_request("POST", {**host, "content-type": "text/plain"}))


def test_nan_in_a_frame_becomes_null_not_a_dead_stream():
    from microvib.master_ui.shell.broadcast import dumps

    assert dumps({"cond": float("nan"), "x": [1.0, float("inf")], "k": 3}) == \
        '{"cond":null,"x":[1.0,null],"k":3}'
