"""The router's access-control list, read as zenoh reads it, against the wire contract.

The publisher of every key in proto/README.md's key table is the only role allowed to put on
it; its subscribers and queriers are allowed to receive it; only the controller puts on
plant/drive; only ui, cli and ads (the ADS server) query controller/cmd; each role
declares only its own liveliness token. The cli role (operator tools: `microvib run`,
diagnostics) may in addition observe every data key and ask for plant/info; it puts
nothing. (The network tests in test_access.py check that zenoh enforces all this.)
"""

from __future__ import annotations

import json
import re

import pytest
import zenoh

from microvib.proto.credentials import ROLES
from microvib.router import DEFAULT_CONFIG
from tests.conftest import REPO

ACL = json.loads(zenoh.Config.from_file(str(DEFAULT_CONFIG)).get_json("access_control"))
RULES = {r["id"]: r for r in ACL["rules"]}
K = "microvib/r1/"  # any rig key


def allowed(role: str, message: str, flow: str, key: str) -> bool:
    """Whether the ACL lets `role` send (ingress) or receive (egress) `message` on `key`."""
    subjects = {s["id"] for s in ACL["subjects"] if role in s.get("usernames", [])}
    for policy in ACL["policies"]:
        if not subjects & set(policy["subjects"]):
            continue
        for rule in (RULES[r] for r in policy["rules"]):
            if message in rule["messages"] and flow in rule["flows"] and any(
                    zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rule["key_exprs"]):
                return True
    return False


def contract() -> list[tuple[str, bool, list[str], list[str]]]:
    """(key, is_queryable, publishers, receivers) from proto/README.md's key table."""
    rows = []
    for line in (REPO / "proto" / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 3 or not re.fullmatch(r"`[a-z0-9]+/[a-z0-9]+`", cells[0]):
            continue
        key, kind, flow = cells[0].strip("`"), cells[1], cells[2]
        src, _, dst = flow.partition("->")
        names = lambda s: [n.strip() for n in s.split(",") if n.strip() in ROLES]  # noqa: E731
        rows.append((key, "queryable" in kind, names(src), names(dst)))
    return rows


CONTRACT = contract()


def test_the_acl_is_on_denies_by_default_and_has_one_subject_per_role() -> None:
    assert ACL["enabled"] is True and ACL["default_permission"] == "deny"
    assert all(r["permission"] == "allow" for r in ACL["rules"])  # deny is the default only
    assert sorted((s["id"], tuple(s["usernames"])) for s in ACL["subjects"]) == \
        sorted((r, (r,)) for r in ROLES)
    assert len(CONTRACT) >= 15, CONTRACT  # the table was found and parsed


@pytest.mark.parametrize("key,queryable,publishers,receivers",
                         [c for c in CONTRACT if not c[1]], ids=lambda v: str(v))
def test_only_the_publisher_of_a_key_may_put_on_it(key: str, queryable: bool,
                                                   publishers: list[str],
                                                   receivers: list[str]) -> None:
    assert publishers, key
    for role in ROLES:
        assert allowed(role, "put", "ingress", K + key) == (role in publishers), (role, key)
    for role in (*receivers, "cli"):
        assert allowed(role, "declare_subscriber", "ingress", K + key), (role, key)
        assert allowed(role, "put", "egress", K + key), (role, key)


@pytest.mark.parametrize("key,queryable,servers,askers",
                         [c for c in CONTRACT if c[1]], ids=lambda v: str(v))
def test_only_the_documented_roles_may_query_a_queryable(key: str, queryable: bool,
                                                         servers: list[str],
                                                         askers: list[str]) -> None:
    if key == "controller/cmd":  # the table writes "ui, cli -> controller"
        servers, askers = askers, servers
    else:
        askers = [*askers, "cli"]  # `microvib run` reports the plant's description
    for role in ROLES:
        asks = allowed(role, "query", "ingress", K + key)
        assert asks == (role in askers), (role, key)
        if asks:
            assert allowed(role, "reply", "egress", K + key), (role, key)
        serves = role in servers
        assert allowed(role, "declare_queryable", "ingress", K + key) == serves, (role, key)
        assert allowed(role, "query", "egress", K + key) == serves, (role, key)
        assert allowed(role, "reply", "ingress", K + key) == serves, (role, key)


def test_drive_and_commands_in_particular() -> None:
    drive, cmd = K + "plant/drive", K + "controller/cmd"
    assert [r for r in ROLES if allowed(r, "put", "ingress", drive)] == ["controller"]
    assert [r for r in ROLES if allowed(r, "query", "ingress", cmd)] == ["ui", "cli", "ads"]
    assert not any(allowed(r, "delete", "ingress", drive) for r in ROLES)


@pytest.mark.parametrize("role", ROLES)
def test_each_role_declares_only_its_own_liveliness_token(role: str) -> None:
    for other in (*ROLES, "anything"):
        assert allowed(role, "liveliness_token", "ingress", K + f"alive/{other}") == \
            (other == role)
    assert allowed(role, "declare_liveliness_subscriber", "ingress", K + "alive/*")
    assert allowed(role, "liveliness_query", "ingress", K + "alive/*")
    assert allowed(role, "liveliness_token", "egress", K + "alive/controller")


def test_nothing_outside_microvib_is_allowed() -> None:
    for role in ROLES:
        for message, flow in (("put", "ingress"), ("query", "ingress"),
                              ("declare_subscriber", "ingress"), ("put", "egress")):
            assert not allowed(role, message, flow, "@/router/local"), (role, message)
            assert not allowed(role, message, flow, "other/r1/plant/drive"), (role, message)
