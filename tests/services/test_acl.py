"""The router's access control as a matrix: key expressions (the ones of the attack report
and generated ones) x operations (put, delete) x roles, on one router and on the
two-router cluster shape. A message reaches a subscriber exactly when its role may write
every key its key expression can stand for (``services.wire.keys.writable``); nothing
else, whatever the wildcards, gets through."""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import pytest
import zenoh

from services.router import RouterConfig, acl, router_config_dict, to_zenoh_config
from services.wire.envelope import MAX_MESSAGE_BYTES
from services.wire.keys import writable
from services.zsession import (ROLES, Credentials, ServiceError, client_config, open_session, read_users,
                               write_default_users)
from tests.services.conftest import free_port

ROOT = Path(__file__).resolve().parents[2]
VICTIM = "slosh/victim"
# the attack report's key expressions, then the job's own keys
REPORTED = ["slosh/*/control", f"{VICTIM}/*", "slosh/**", "**", "slosh/*/*", f"{VICTIM}/control/**",
            "*/victim/control", f"{VICTIM}/control", f"{VICTIM}/c$*", "slosh/*/con$*", "slosh/victim/**/control"]
CLIENT_ROLES = [r for r in ROLES if r != "router"]
LISTEN = [f"{VICTIM}/control", f"{VICTIM}/probes", f"{VICTIM}/impacts", f"{VICTIM}/log/solver",
          f"{VICTIM}/particles/0", "slosh/**"]


def generated() -> list[str]:
    """Every key expression built from these chunk choices that intersects a job key."""
    chunks = [["slosh", "*", "**", "sl$*"], ["victim", "*", "**", "vic$*", "$*"],
              ["control", "probes", "impacts", "*", "**", "con$*", "$*l", "log"], ["", "/**", "/*", "/solver"]]
    out = set()
    for a, b, c, tail in itertools.product(*chunks):
        try:
            ke = str(zenoh.KeyExpr.autocanonize(f"{a}/{b}/{c}{tail}"))
        except zenoh.ZError:
            continue
        if any(zenoh.KeyExpr(ke).intersects(zenoh.KeyExpr(k)) for k in LISTEN):
            out.add(str(ke))
    return sorted(out)


KEYS = sorted({str(zenoh.KeyExpr.autocanonize(k)) for k in REPORTED} | set(generated()))


def may(role: str, op: str, ke: str) -> bool:
    """The contract: a put passes when one of the role's keys includes the key expression."""
    return op == "put" and any(zenoh.KeyExpr(w).includes(zenoh.KeyExpr(ke)) for w in writable(role))


def run_matrix(stack, listen_on: str, send_on: str) -> tuple[set, set]:
    got: set = set()

    def on(sample):
        body = sample.payload.to_bytes() or (sample.attachment.to_bytes() if sample.attachment else b"")
        got.add(body.decode())

    with open_session([listen_on], stack.creds("viewer")) as lis:
        subs = [lis.declare_subscriber(k, on) for k in LISTEN]
        sessions = {r: open_session([send_on], stack.creds(r)) for r in CLIENT_ROLES}
        try:
            time.sleep(1.0)  # subscriptions reach the sending router
            for role, op, ke in itertools.product(CLIENT_ROLES, ("put", "delete"), KEYS):
                tag = f"{role}|{op}|{ke}"
                if op == "put":
                    sessions[role].put(ke, tag)
                else:
                    sessions[role].delete(ke, attachment=tag.encode())
            expected = {f"{r}|{o}|{k}" for r, o, k in itertools.product(CLIENT_ROLES, ("put", "delete"), KEYS)
                        if may(r, o, k)}
            end = time.monotonic() + 10
            while not expected <= got and time.monotonic() < end:
                time.sleep(0.1)
            time.sleep(0.5)  # anything that should not arrive has had its chance
        finally:
            for s in sessions.values():
                s.close()
            for s in subs:
                s.undeclare()
    return got, expected


def check(got: set, expected: set) -> None:
    leaked = sorted(got - expected)
    assert not leaked, f"{len(leaked)} messages passed the ACL that must not: {leaked[:10]}"
    missing = sorted(expected - got)
    assert not missing, f"{len(missing)} allowed messages did not arrive: {missing[:10]}"
    # the matrix has teeth: every non-operator role tried the control key, and every role wrote its own
    assert any(t.startswith("operator|put|slosh/victim/control") for t in expected)
    assert not any("control" in t and not t.startswith("operator|") for t in got)


def test_key_space_is_large_enough():
    assert len(KEYS) > 400, len(KEYS)
    control = zenoh.KeyExpr(f"{VICTIM}/control")
    assert sum(zenoh.KeyExpr(k).intersects(control) for k in KEYS) > 100


def test_acl_matrix_one_router(module_stack):
    check(*run_matrix(module_stack, module_stack.endpoint, module_stack.endpoint))


def test_acl_matrix_two_routers(module_stack):
    """The attacker on a compute-node router, the job's subscribers on the head router, and
    the other way round: each router enforces the rules on its own clients. The compute
    router takes its clients on a Unix socket and knows its upstream by the tcp link."""
    compute = f"unixsock-stream/{module_stack.home}/compute.sock"
    r2 = module_stack.start("router", "--listen", compute, "--connect", module_stack.endpoint, name="router-compute")
    r2.wait_for("listening on")
    try:
        check(*run_matrix(module_stack, module_stack.endpoint, compute))
        check(*run_matrix(module_stack, compute, module_stack.endpoint))
    finally:
        r2.stop()


def test_connecting_router_refuses_clients_on_its_upstream_protocol(tmp_path):
    users = tmp_path / "users.txt"
    write_default_users(users)
    cfg = RouterConfig(listen=["tcp/127.0.0.1:7448"], connect=["tcp/127.0.0.1:7447"], users_file=users)
    with pytest.raises(ServiceError, match="--listen tcp/127.0.0.1:7448: .*unixsock-stream"):
        router_config_dict(cfg)
    conf, _ = router_config_dict(RouterConfig(listen=[f"unixsock-stream/{tmp_path}/z.sock"],
                                              connect=["tcp/127.0.0.1:7447"], users_file=users))
    assert {"id": "upstream-router", "link_protocols": ["tcp"]} in conf["access_control"]["subjects"]
    head, _ = router_config_dict(RouterConfig(users_file=users))
    assert not any("link_protocols" in s for s in head["access_control"]["subjects"])


@pytest.mark.parametrize("name,upstream", [("router-head.json5", None), ("router-compute.json5", ["tcp"])])
def test_deploy_configs_carry_the_generated_acl(name, upstream):
    """The cluster configurations, read by Zenoh's own parser, hold exactly the ACL that
    ``slosh router`` generates for the example users."""
    conf = zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh" / name))
    got = json.loads(conf.get_json("access_control"))
    want = acl(read_users(ROOT / "deploy" / "zenoh" / "users.example.txt"), upstream)
    assert got["default_permission"] == "deny" and got["enabled"]

    def norm(d):  # Zenoh fills the optional fields with null
        return [{k: v for k, v in x.items() if v is not None} for x in d]

    for part in ("rules", "subjects", "policies"):
        assert norm(got[part]) == norm(want[part]), part


def test_users_file_from_before_the_roles(tmp_path):
    """A generated file with the old member role is upgraded at router start; a hand-written
    one is refused naming the line."""
    old = tmp_path / "users.txt"
    old.write_text("# slosh Zenoh users: name:password:role (operator may command jobs; member may not)\n"
                   "operator:pw1:operator\nmember:pw2:member\nrouter:pw3:router\n")
    old.chmod(0o600)
    conf, notes = router_config_dict(RouterConfig(users_file=old))
    assert any("replaced by solver, service and viewer" in n for n in notes)
    users = {u.role: u for u in read_users(old)}
    assert set(users) == set(ROLES) and users["operator"].password == "pw1"
    assert oct(old.stat().st_mode & 0o777) == "0o600"
    hand = tmp_path / "hand.txt"
    hand.write_text("gw:pw:operator\nalice:pw:member\nr:pw:router\n")
    hand.chmod(0o600)
    with pytest.raises(ServiceError, match=r"hand.txt:2: role member is gone"):
        router_config_dict(RouterConfig(users_file=hand))


def test_a_message_beyond_the_size_bound_is_dropped_at_the_router(tmp_path, monkeypatch):
    """Zenoh takes messages of up to 1 GiB by default: one authenticated client could make the
    router (and every subscriber) buffer that much. The router and every client of the system
    take at most MAX_MESSAGE_BYTES; here a router with a 1 MiB bound drops a 2 MiB put of a
    solver and keeps delivering what fits, on the same session."""
    monkeypatch.setenv("SLOSH_HOME", str(tmp_path))
    users = tmp_path / "users.txt"
    write_default_users(users)
    creds = {u.role: Credentials(u.name, u.password) for u in read_users(users)}
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf, _ = router_config_dict(RouterConfig(listen=[ep], users_file=users, max_message=1 << 20))
    assert conf["transport"]["link"]["rx"]["max_message_size"] == 1 << 20
    assert json.loads(client_config().get_json("transport/link/rx/max_message_size")) == MAX_MESSAGE_BYTES
    got = []
    with zenoh.open(to_zenoh_config(conf)), open_session([ep], creds["viewer"]) as lis, \
            open_session([ep], creds["solver"]) as sol:
        sub = lis.declare_subscriber("slosh/j/probes", lambda s: got.append(len(s.payload.to_bytes())))
        time.sleep(0.5)
        for size in (1000, 2 << 20, 900_000, 1001):
            sol.put("slosh/j/probes", b"x" * size)
            time.sleep(0.3)
        end = time.monotonic() + 5
        while len(got) < 3 and time.monotonic() < end:
            time.sleep(0.1)
        time.sleep(0.5)
        sub.undeclare()
    assert got == [1000, 900_000, 1001]


@pytest.mark.parametrize("name", ["router-head.json5", "router-compute.json5", "client.json5"])
def test_deploy_configs_bound_the_message_size(name):
    conf = zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh" / name))
    assert json.loads(conf.get_json("transport/link/rx/max_message_size")) == MAX_MESSAGE_BYTES


def test_a_snapshot_beyond_the_bound_is_decimated_by_the_publisher(module_stack, tmp_path, monkeypatch):
    """The solver's publisher sends every k-th particle of a snapshot that would not fit in
    one message (here the bound stands at 100 points), and says so in ParticlesInfo."""
    import services.publisher as publisher
    from services.wire import models
    from tests.services import synthetic

    monkeypatch.setattr(publisher, "WIRE_POINTS", 100)
    infos, clouds = [], []
    with open_session([module_stack.endpoint], module_stack.creds("viewer")) as lis:
        subs = [lis.declare_subscriber("slosh/dec/particles/0/info",
                                       lambda s: infos.append(models.ParticlesInfo.decode(s.payload.to_bytes()))),
                lis.declare_subscriber("slosh/dec/particles/0", lambda s: clouds.append(len(s.payload.to_bytes())))]
        sink = publisher.ZenohSink(publisher.StreamOptions(job="dec", connect=[module_stack.endpoint],
                                                           creds=module_stack.creds("solver"), out_dir=str(tmp_path),
                                                           job_key=module_stack.job_key("dec"), linger=0.0))
        sink.connect()
        time.sleep(0.5)
        synthetic.play([sink], 2048, snapshot_every=8, points=1000)
        end = time.monotonic() + 5
        while not (infos and clouds) and time.monotonic() < end:
            time.sleep(0.1)
        for s in subs:
            s.undeclare()
    assert infos and clouds, (infos, clouds)
    assert (infos[0].particles, infos[0].decimation, infos[0].points) == (1000, 10, 100)
    assert clouds[0] < 100 * 20 + 1000
