"""schemathesis against the gateway's OpenAPI document over a real HTTP server (uvicorn on
127.0.0.1, the real app with the stand-in launcher of tests/gateway/standin.py): generated
valid and invalid requests to every operation (OGC API - Processes and /v1), with the
operator's token and without, and every check schemathesis has (``--checks all``: no 5xx,
documented status codes, content types and headers, responses that match their schemas,
invalid data refused, valid data accepted, auth enforced, a dismissed job gone), with the one
narrowing of tests/gateway/schemathesis.toml, which says why."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.gateway.test_api import OP, VIEW
from tests.services.conftest import free_port

ST = Path(sys.executable).parent / "st"


@pytest.fixture
def standin(tmp_path):
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "tests.gateway.standin", str(tmp_path), str(port),
                          f"{OP}:operator,{VIEW}:viewer"], stdout=open(tmp_path / "gateway.log", "w"), stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    end = time.monotonic() + 60
    while True:
        try:
            urllib.request.urlopen(base + "/healthz", timeout=1)
            break
        except OSError:
            assert time.monotonic() < end and p.poll() is None, (tmp_path / "gateway.log").read_text()
            time.sleep(0.2)
    yield base, tmp_path
    p.terminate()
    p.wait(30)


@pytest.mark.parametrize("token", [OP, None], ids=["operator", "no-token"])
def test_schemathesis_all_checks(standin, token):
    base, tmp = standin
    report = tmp / f"st-{'op' if token else 'anon'}.json"
    cmd = [str(ST), "--config-file", str(Path(__file__).with_name("schemathesis.toml")), "run", f"{base}/openapi.json",
           "--checks", "all", "--max-examples", "60",
           "--seed", "8", "--no-color", "--workers", "1", "--request-timeout", "20",
           "--report", "ndjson", "--report-ndjson-path", str(report)]
    if token:
        cmd += ["--header", f"Authorization: Bearer {token}"]
    # one worker: with two, hypothesis parses lambda sources from two threads and CPython 3.11.7's
    # ast (gh-106905, fixed in later releases) can fail with "AST constructor recursion depth
    # mismatch", a schemathesis runtime error that is no finding about the gateway (seen once in
    # `make test`, 2026-12-18); with one worker both roles took 57 s (alone, this 2-core VM)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp)  # its cache stays in tmp
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:] + (tmp / "gateway.log").read_text()[-3000:]
    events = [json.loads(line) for line in report.read_text().splitlines() if line.strip()]
    assert len(events) > 20  # it did exercise the API
    # every operation of the document was tested
    doc = json.loads(urllib.request.urlopen(f"{base}/openapi.json").read())
    n_ops = sum(len(v) for v in doc["paths"].values())
    assert n_ops >= 25 and f"Tested: {n_ops}" in r.stdout, r.stdout[-3000:]
