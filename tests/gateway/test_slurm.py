"""The Slurm launcher against a real single-node Slurm (Debian's slurmctld, slurmd, munge),
started by the test in a network namespace of its own so it is reachable on loopback only.
The steps are in tests/gateway/slurm_scenario.py (run inside the namespace)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

NEEDED = ("slurmctld", "slurmd", "munged", "sbatch", "squeue", "scancel", "unshare", "ip")


def _why_not() -> str | None:
    missing = [c for c in NEEDED if not (shutil.which(c) or os.path.exists(f"/usr/sbin/{c}"))]
    if missing:
        return (f"needs {', '.join(missing)} (Debian's slurm-wlm and munge, deploy/system-packages.txt; "
                "`make install` as root installs them)")
    if os.geteuid() != 0:
        return "starting slurmctld/slurmd in a network namespace needs root"
    r = subprocess.run(["unshare", "--net", "sh", "-c", NETNS + " && true"], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot make a network namespace here: {r.stderr.strip()}"
    return None


# loopback, plus an address on a bridge with no ports: the daemons' wildcard (AI_ADDRCONFIG)
# listen sockets need a non-loopback address to resolve; nothing outside can reach it
NETNS = ("ip link set lo up && ip link add slosh0 type bridge && ip addr add 169.254.77.1/32 dev slosh0 "
         "&& ip link set slosh0 up")


@pytest.mark.timeout(900)
def test_slurm_launcher_against_a_real_single_node_slurm(tmp_path):
    why = _why_not()
    if why:
        pytest.skip(why)
    r = subprocess.run(["unshare", "--net", "sh", "-c", f"{NETNS} && exec {sys.executable} -m tests.gateway.slurm_scenario "
                        f"{tmp_path}"], capture_output=True, text=True, timeout=840, cwd=os.getcwd())
    print(r.stdout[-4000:])
    logs = ""
    if r.returncode != 0:
        from tests.gateway.slurm_cluster import SlurmCluster

        logs = SlurmCluster(tmp_path / "slurm").logs()
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-4000:] + logs
    assert "all Slurm launcher steps held" in r.stdout
