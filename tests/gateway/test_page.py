"""The jobs page in a real browser: Debian's headless Chromium driven by Selenium through
Debian's chromedriver, against ``slosh gateway`` (uvicorn on 127.0.0.1) running real
solver jobs. Load the page, give the token once, submit a quick job, see the bar move,
pause it, open its Table 4-6 statistics."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services import stack
from services.analytics import headline
from services.wire.models import StatsMsg
from tests.gateway.test_api import OP, call, start_gateway
from tests.services import synthetic
from tests.services.conftest import free_port

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(not (CHROMIUM and DRIVER),
                                reason="needs Debian's chromium and chromium-driver (deploy/system-packages.txt; "
                                       "`make install` as root installs them)")


def browser(tmp: Path, width=1500, height=700):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", f"--window-size={width},{height}",
              f"--user-data-dir={tmp / 'chromium-profile'}", "--no-first-run", "--disable-extensions"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(DRIVER, log_output=str(tmp / "chromedriver.log")), options=opts)


def until(cond, timeout=60.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def test_jobs_page_submit_watch_pause(tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    port = free_port()
    base = f"http://127.0.0.1:{port}"
    g = start_gateway(tmp_path, port, env={**os.environ, "SLOSH_GATEWAY_VIEWER_URL": "http://127.0.0.1:9/?url=x"})
    d = browser(tmp_path)
    try:
        d.get(base + "/")
        auth = d.find_element(By.ID, "auth")
        assert auth.is_displayed()  # no token yet: asked for
        d.find_element(By.ID, "token").send_keys(OP)
        d.find_element(By.ID, "save-token").click()
        until(lambda: not auth.is_displayed(), 5, "the token box to close")
        until(lambda: "sloshing-2d" in [o.get_attribute("value") for o in Select(d.find_element(By.ID, "case")).options],
              10, "the case list")
        Select(d.find_element(By.ID, "case")).select_by_value("sloshing-2d")
        d.find_element(By.ID, "overrides").send_keys("resolution.H_over_dr=16 time.t_end=30")
        d.find_element(By.CSS_SELECTOR, "#submit button[type=submit]").click()

        row = until(lambda: d.find_elements(By.CSS_SELECTOR, "#jobs tr[data-job]"), 10, "the job's row")[0]
        jid = row.get_attribute("data-job")
        until(lambda: row.get_attribute("data-state") == "running", 60, "running")
        f1 = until(lambda: float(row.get_attribute("data-fraction") or 0) or None, 60, "progress")
        w1 = row.find_element(By.CSS_SELECTOR, ".bar > div").value_of_css_property("width")
        f2 = until(lambda: (f := float(row.get_attribute("data-fraction"))) > f1 and f, 60, "the bar to move")
        w2 = row.find_element(By.CSS_SELECTOR, ".bar > div").value_of_css_property("width")
        assert f2 > f1 and float(w2[:-2]) > float(w1[:-2]), (f1, f2, w1, w2)
        assert float(row.find_element(By.CSS_SELECTOR, ".rate").text) > 0
        assert row.find_element(By.CSS_SELECTOR, ".eta").text  # an ETA while running
        assert row.find_element(By.CSS_SELECTOR, "a.viewer").get_attribute("href").startswith("http://127.0.0.1:9/")
        assert not row.find_element(By.CSS_SELECTOR, "button.resume").is_enabled()

        row.find_element(By.CSS_SELECTOR, "button.pause").click()
        until(lambda: row.get_attribute("data-state") == "paused", 120, "paused")
        run = json.loads((tmp_path / "jobs" / jid / "run.json").read_text())
        assert run["state"] == "paused" and run["reason"] == "pause requested"
        assert list((tmp_path / "jobs" / jid / "checkpoints").glob("*.h5")), "the pause wrote no checkpoint"
        assert row.find_element(By.CSS_SELECTOR, "button.resume").is_enabled()
        assert not row.find_element(By.CSS_SELECTOR, "button.pause").is_enabled()
        assert float(row.get_attribute("data-fraction")) < 1.0

        # the statistics of the record so far (the offline engine writes them where the live service would)
        r = subprocess.run([str(Path(sys.executable).parent / "slosh"), "pot", str(tmp_path / "jobs" / jid), "--threshold",
                            "0.05bar", "--bootstrap", "0", "--out", str(tmp_path / "jobs" / jid / "analytics")],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        st = json.loads((tmp_path / "jobs" / jid / "analytics" / "stats.json").read_text())
        row.find_element(By.CSS_SELECTOR, "button.stats-toggle").click()
        until(lambda: d.find_elements(By.CSS_SELECTOR, f'tr[data-stats-for="{jid}"] table.stats-table'), 10,
              "the statistics table")
        cells = d.execute_script(  # read in one go: the page redraws the table when the statistics change
            "const t = document.querySelector(`tr[data-stats-for='${arguments[0]}'] table.stats-table`);"
            "return [...t.rows].slice(1).map((r) => [...r.cells].map((c) => c.textContent));", jid)
        assert [c[0] for c in cells] == [r["probe"] for r in st["rows"]]
        assert [int(c[1]) for c in cells] == [r["count"] for r in st["rows"]]
        # the headline on a record with many impacts (the synthetic one of the analytics tests,
        # analysed into this job's analytics directory): the page's cells are the shared
        # formatter's cells of the gateway's statistics, and those are what `slosh pot` prints
        many = tmp_path / "many"
        synthetic.many_impacts(many)
        pot = subprocess.run([str(Path(sys.executable).parent / "slosh"), "pot", str(many), "--bootstrap", "100",
                              "--format", "json", "--out", str(tmp_path / "jobs" / jid / "analytics")],
                             capture_output=True, text=True)
        assert pot.returncode == 0, pot.stderr
        mine = StatsMsg.model_validate_json(pot.stdout)
        msg = stack.fetch_stats(lambda path: call(base, "GET", path)[1], jid)
        assert msg == mine
        rows, empty = headline.shown(msg)
        want = [headline.columns(msg)] + [headline.cells(r, msg) for r in rows]
        read = ("const t = document.querySelector(`tr[data-stats-for='${arguments[0]}'] table.headline-table`);"
                "return t && [[...t.rows[0].cells].map((c) => c.textContent),"
                "             ...[...t.rows].slice(1).map((r) => [...r.cells].map((c) => c.textContent))];")
        until(lambda: d.execute_script(read, jid) == want, 20, "the page's headline to equal the shared formatter's")
        assert len(rows) == 6 and any(r.headline.p_at_e is not None for r in rows)
        clean = d.execute_script(read.replace("headline-table", "headline-clean"), jid)
        assert clean[1:] == [headline.cells(r, msg, clean=True) for r in rows if any(r.flagged.values())]
        assert d.find_element(By.CSS_SELECTOR, f'tr[data-stats-for="{jid}"] .no-impacts').text == \
            f"no impacts: {', '.join(empty)}"
        if os.environ.get("SLOSH_SCREENSHOT"):
            d.save_screenshot(os.environ["SLOSH_SCREENSHOT"])

        # the cancel button, then the token is not asked again on reload
        row.find_element(By.CSS_SELECTOR, "button.cancel").click()
        until(lambda: row.get_attribute("data-state") == "cancelled", 30, "cancelled")
        d.refresh()
        assert not d.find_element(By.ID, "auth").is_displayed()
        until(lambda: d.find_elements(By.CSS_SELECTOR, f'#jobs tr[data-job="{jid}"][data-state="cancelled"]'), 10, "the row")
        assert call(base, "GET", f"/v1/jobs/{jid}")[1]["status"] == "cancelled"
    finally:
        d.quit()
        g.terminate()
        g.wait(30)


def test_page_refuses_a_wrong_token(tmp_path):
    port = free_port()
    g = start_gateway(tmp_path, port)
    d = browser(tmp_path)
    try:
        from selenium.webdriver.common.by import By

        d.get(f"http://127.0.0.1:{port}/#token=not-a-token")
        until(lambda: d.find_element(By.ID, "auth").is_displayed(), 10, "the token box")
        assert "refused" in d.find_element(By.ID, "msg").text
        assert "#token" not in d.current_url  # the fragment is dropped from the address bar
    finally:
        d.quit()
        g.terminate()
        g.wait(30)
