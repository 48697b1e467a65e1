"""deploy/: the systemd units parse (systemd-analyze verify, with the ExecStart programs
pointed at this environment), the Slurm template renders to a script bash accepts."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gateway.slurm import TEMPLATE, SlurmLauncher
from gateway.store import Job, JobStore
from solver.states import JobState

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


@pytest.mark.skipif(not shutil.which("systemd-analyze"), reason="needs systemd-analyze (Debian's systemd)")
def test_systemd_units_verify(tmp_path):
    slosh = Path(sys.executable).parent / "slosh"
    units = []
    for unit in sorted((DEPLOY / "systemd").glob("*.service")):
        text = unit.read_text().replace("/opt/slosh/.venv/bin/slosh", str(slosh))
        text = text.replace("User=slosh", "User=root").replace("Group=slosh", "Group=root")
        (tmp_path / unit.name).write_text(text)
        units.append(str(tmp_path / unit.name))
    assert len(units) == 5
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", *units], capture_output=True, text=True)
    problems = [ln for ln in r.stderr.splitlines() if "slosh-" in ln and "EnvironmentFile" not in ln]
    assert r.returncode == 0 or not problems, r.stderr


def test_slurm_template_renders_to_a_valid_script(tmp_path):
    store = JobStore(tmp_path / "jobs.sqlite")
    launcher = SlurmLauncher(store, threads=4, options="--partition=compute --account=lng", time_limit="2-00:00:00",
                             grace=600)
    job = Job("lng-sw-1234", {}, "lng-sw", 8, JobState.QUEUED, str(tmp_path / "jobs" / "lng-sw-1234"), resume=True)
    text = launcher.script(job)
    assert "$" not in text.replace("${SLURM_JOB_ID}", "").replace("${SLURM_JOB_NODELIST}", "")
    for line in ("#SBATCH --ntasks=8", "#SBATCH --cpus-per-task=4", "#SBATCH --signal=B:USR1@600",
                 "#SBATCH --partition=compute", "#SBATCH --account=lng", "#SBATCH --time=2-00:00:00"):
        assert line in text.splitlines(), line
    assert f"exec {Path(sys.executable).parent / 'slosh'} resume {job.out_dir}" in text
    (tmp_path / "s.sh").write_text(text)
    assert subprocess.run(["bash", "-n", str(tmp_path / "s.sh")]).returncode == 0
    assert TEMPLATE.parent == DEPLOY / "slurm"


def test_slurm_launcher_polls_every_2_s_unless_told(tmp_path, monkeypatch):
    from gateway.app import Settings

    store = JobStore(tmp_path / "jobs.sqlite")
    monkeypatch.delenv("SLOSH_GATEWAY_SLURM_POLL", raising=False)
    assert SlurmLauncher.from_settings(store, Settings()).poll == 2.0  # gentle on a shared slurmctld
    monkeypatch.setenv("SLOSH_GATEWAY_SLURM_POLL", "0.5")  # what tests/gateway/slurm_scenario.py uses
    assert SlurmLauncher.from_settings(store, Settings()).poll == 0.5
