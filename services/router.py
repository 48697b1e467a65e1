"""``slosh router``: a Zenoh router for the system, with authentication and access control.

Python ``zenoh`` in router mode is what runs here; ``zenohd`` (``cargo install zenohd``)
is the production option and takes the same configuration: ``slosh router
--print-config > router.json5`` then ``zenohd -c router.json5``. Multi-host examples are in
``deploy/zenoh/``.

Access control: every client authenticates (user/password) and everything not allowed is
denied (``default_permission: deny``). Every role may subscribe to and query the job keys;
each role may put (and answer queries, and hold the liveliness tokens of its publisher
caches) only on the streams it writes (``services.wire.keys.writable``): ``solver`` a job's
data, ``service`` impacts and stats, ``operator`` (the gateway) control, ``viewer``
nothing. Zenoh allows a rule's key expression only when it *includes* the message's, so a
put on ``slosh/victim/*`` or ``**`` is included by no allow rule and is dropped at the
router. Nobody may delete. Routers authenticate to each other with a ``router`` user and
forward what the first router let in.
"""

from __future__ import annotations

import json
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from services import signing
from services.wire.envelope import MAX_MESSAGE_BYTES
from services.wire.keys import ROOT, writable
from services.zsession import (DEFAULT_ENDPOINT, ROLES, ServiceError, User, default_users_file, read_users,
                               stop_on_signals, upgrade_generated_users, write_default_users)
from solver.private import write_private


@dataclass
class RouterConfig:
    listen: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    connect: list[str] = field(default_factory=list)  # other routers (multi-host)
    users_file: Path | None = None  # default $SLOSH_HOME/zenoh/users.txt, generated when missing
    auth: bool = True
    max_message: int = MAX_MESSAGE_BYTES  # bytes; a larger message from any link is dropped here


#: the job keys and, ``@adv`` being a verbatim chunk that ``**`` does not match, the keys of
#: the publisher caches and miss detection of zenoh-ext's advanced publishers and subscribers
_ALL = [f"{ROOT}/**", f"{ROOT}/**/@adv/**"]
_READ = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
_WRITE = ["put", "declare_queryable", "reply", "liveliness_token"]
_EVERY = _READ + _WRITE + ["delete"]
WRITERS = ("solver", "service", "operator")


def acl(users: list[User], upstream: list[str] | None = None) -> dict:
    """Default deny; reading for every role; each role's writes on its own streams only.

    ``upstream``: the link protocols of this router's connections to other routers (a
    compute-node router). Zenoh's user/password authentication is one-way: the router that
    connects proves who it is, the one it connects to does not, so the connecting router
    tells its upstream apart by link protocol, and its own clients use another one
    (``unixsock-stream``; ``router_config_dict`` refuses a listener on an upstream protocol)."""
    names = {role: [u.name for u in users if u.role == role] for role in ROLES}
    rules = [{"id": "read", "permission": "allow", "flows": ["ingress"], "messages": _READ, "key_exprs": _ALL},
             # the presence token of an advanced subscriber (subscriber_detection), not data
             {"id": "presence", "permission": "allow", "flows": ["ingress"], "messages": ["liveliness_token"],
              "key_exprs": [f"{ROOT}/**/@adv/sub/**"]},
             {"id": "receive", "permission": "allow", "flows": ["egress"], "messages": _EVERY, "key_exprs": _ALL},
             {"id": "route", "permission": "allow", "flows": ["ingress", "egress"], "messages": _EVERY,
              "key_exprs": _ALL}]
    subjects = [{"id": f"role-{role}", "usernames": names[role]} for role in ROLES if names[role]]
    policies = [{"id": f"{role}-reads", "rules": ["read", "presence", "receive"], "subjects": [f"role-{role}"]}
                for role in ROLES if names[role] and role != "router"]
    if names["router"]:
        policies.append({"id": "router-routes", "rules": ["route"], "subjects": ["role-router"]})
    if upstream:
        subjects.append({"id": "upstream-router", "link_protocols": sorted(set(upstream))})
        policies.append({"id": "upstream-routes", "rules": ["route"], "subjects": ["upstream-router"]})
    for role in WRITERS:
        keys = writable(role)
        rules.append({"id": f"write-{role}", "permission": "allow", "flows": ["ingress"], "messages": _WRITE,
                      "key_exprs": keys + [f"{k}/@adv/**" for k in keys]})
        if names[role]:
            policies.append({"id": f"{role}-writes", "rules": [f"write-{role}"], "subjects": [f"role-{role}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def router_config_dict(cfg: RouterConfig) -> tuple[dict, list[str]]:
    """The Zenoh router configuration (also valid for ``zenohd -c``) and lines to print."""
    notes = []
    conf: dict = {"mode": "router", "listen": {"endpoints": cfg.listen}, "connect": {"endpoints": cfg.connect},
                  "scouting": {"multicast": {"enabled": False}},
                  "transport": {"link": {"rx": {"max_message_size": cfg.max_message}}}}
    if not cfg.auth:
        notes.append("warning: authentication and access control are off: any client may command any job")
        return conf, notes
    path = cfg.users_file or default_users_file()
    if not path.exists():
        write_default_users(path)
        notes.append(f"generated Zenoh users (owner-only) in {path}")
    if path.stat().st_mode & 0o077:
        raise ServiceError(f"{path}: the users file must be readable by its owner only (chmod 600 {path})")
    if signing.ensure_master():
        notes.append(f"generated the job signing master key (owner-only) in {signing.master_file()}")
    if upgrade_generated_users(path):
        notes.append(f"{path}: the member user is replaced by solver, service and viewer users (issue 15 roles)")
    users = read_users(path)
    routers = [u for u in users if u.role == "router"]
    if not routers:
        raise ServiceError(f"{path}: needs a user of role router (the router's own identity)")
    dictionary = path.with_name(path.stem + ".zenoh-dictionary")
    write_private(dictionary, "".join(f"{u.name}:{u.password}\n" for u in users))
    conf["transport"]["auth"] = {"usrpwd": {"user": routers[0].name, "password": routers[0].password,
                                            "dictionary_file": str(dictionary)}}
    upstream = sorted({ep.split("/", 1)[0] for ep in cfg.connect})
    clash = [ep for ep in cfg.listen if ep.split("/", 1)[0] in upstream]
    if clash:
        raise ServiceError(f"--listen {clash[0]}: a router that connects to another over {', '.join(upstream)} "
                           f"takes its own clients on another protocol (e.g. --listen unixsock-stream/<dir>/zenoh.sock): "
                           f"the upstream router is recognised by its link protocol, since it does not authenticate "
                           f"to the router that connects to it")
    conf["access_control"] = acl(users, upstream)
    return conf, notes


def to_zenoh_config(conf: dict) -> zenoh.Config:
    c = zenoh.Config()
    for k, v in conf.items():
        c.insert_json5(k, json.dumps(v))
    return c


def main(cfg: RouterConfig, *, print_config: bool = False, ready=None, stop: threading.Event | None = None) -> int:
    conf, notes = router_config_dict(cfg)
    for n in notes:
        print(n, file=sys.stderr)
    if print_config:
        print(json.dumps(conf, indent=2))
        return 0
    stop = stop_on_signals(stop)
    try:
        session = zenoh.open(to_zenoh_config(conf))
    except zenoh.ZError as err:
        raise ServiceError(f"cannot start the router on {', '.join(cfg.listen)}: {err}") from None
    with session:
        print(f"slosh router {session.info.zid()} listening on {', '.join(cfg.listen)}"
              f"{' (auth + ACL on)' if cfg.auth else ''}", file=sys.stderr, flush=True)
        if ready is not None:
            ready()
        stop.wait()
    return 0
