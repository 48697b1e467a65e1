"""``slosh router``: a Zenoh router for the system, with authentication and access control.

Python ``zenoh`` in router mode is what runs here; ``zenohd`` (``cargo install zenohd``)
is the production option and takes the same configuration: ``slosh router
--print-config > router.json5`` then ``zenohd -c router.json5``. Multi-host examples are in
``deploy/zenoh/``.

Access control: every client authenticates (user/password); the users of role ``member``
(solver ranks, recorder, analytics, viewer) may publish and subscribe to everything but
may not put on ``slosh/*/control``; only ``operator`` users (the gateway) may command jobs.
Routers authenticate to each other with a ``router`` user.
"""

from __future__ import annotations

import json
import os
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from services.wire.keys import ROOT
from services.zsession import (DEFAULT_ENDPOINT, ServiceError, User, default_users_file, read_users, stop_on_signals,
                               write_default_users)


@dataclass
class RouterConfig:
    listen: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    connect: list[str] = field(default_factory=list)  # other routers (multi-host)
    users_file: Path | None = None  # default $SLOSH_HOME/zenoh/users.txt, generated when missing
    auth: bool = True


def acl(users: list[User]) -> dict:
    """Deny ``put``/``delete`` on every job's control key to the member users."""
    members = [u.name for u in users if u.role == "member"]
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": [{"id": "no-control", "permission": "deny", "flows": ["ingress"],
                   "messages": ["put", "delete"], "key_exprs": [f"{ROOT}/*/control"]}],
        "subjects": [{"id": "members", "usernames": members}] if members else [],
        "policies": [{"rules": ["no-control"], "subjects": ["members"]}] if members else [],
    }


def router_config_dict(cfg: RouterConfig) -> tuple[dict, list[str]]:
    """The Zenoh router configuration (also valid for ``zenohd -c``) and lines to print."""
    notes = []
    conf: dict = {"mode": "router", "listen": {"endpoints": cfg.listen}, "connect": {"endpoints": cfg.connect},
                  "scouting": {"multicast": {"enabled": False}}}
    if not cfg.auth:
        notes.append("warning: authentication and access control are off: any client may command any job")
        return conf, notes
    path = cfg.users_file or default_users_file()
    if not path.exists():
        write_default_users(path)
        notes.append(f"generated Zenoh users (owner-only) in {path}")
    if path.stat().st_mode & 0o077:
        raise ServiceError(f"{path}: the users file must be readable by its owner only (chmod 600 {path})")
    users = read_users(path)
    routers = [u for u in users if u.role == "router"]
    if not routers:
        raise ServiceError(f"{path}: needs a user of role router (the router's own identity)")
    dictionary = path.with_name(path.stem + ".zenoh-dictionary")
    fd = os.open(dictionary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write("".join(f"{u.name}:{u.password}\n" for u in users))
    conf["transport"] = {"auth": {"usrpwd": {"user": routers[0].name, "password": routers[0].password,
                                             "dictionary_file": str(dictionary)}}}
    conf["access_control"] = acl(users)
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
