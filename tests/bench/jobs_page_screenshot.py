"""A screenshot of the jobs page of a running stack (`slosh up --data DIR`) in headless
Chromium, the statistics of the first job with any opened:

    python -m tests.bench.jobs_page_screenshot --data demo-stack --out dashboards/screenshots/jobs-page.png
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from services.stack import token
from tests.gateway.test_page import browser


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--open", help="job whose statistics to open (default: the first with statistics)")
    args = ap.parse_args()
    info = json.loads((args.data / "stack.json").read_text())
    from selenium.webdriver.common.by import By

    with tempfile.TemporaryDirectory() as tmp:
        d = browser(Path(tmp), width=1600, height=560)
        try:
            d.get(f"{info['gateway']}/#token={token(args.data)}")
            time.sleep(2.5)
            rows = d.find_elements(By.CSS_SELECTOR, "#jobs tr[data-job]")
            for r in rows:
                if args.open in (None, r.get_attribute("data-job")) and r.find_element(By.CSS_SELECTOR, ".impacts").text:
                    r.find_element(By.CSS_SELECTOR, "button.stats-toggle").click()
                    break
            time.sleep(2.5)
            h = d.execute_script("return document.body.scrollHeight")
            d.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                              {"width": 1600, "height": h + 20, "deviceScaleFactor": 1, "mobile": False})
            time.sleep(0.5)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            d.save_screenshot(str(args.out))
        finally:
            d.quit()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
