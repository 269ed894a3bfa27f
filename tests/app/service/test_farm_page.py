"""The farm page (static/farm.html, farm.js): served beside the dashboard, which links to it;
every API path it calls is in the spec; and in headless Chromium, on a live service whose store
holds two other cells, it lists every cell with its state, today's counts and success rate, and
a link only to an http(s) dashboard (a hostile URL in the store is not made a link); the cell's
own dashboard counts only its own cell's attempts."""

from __future__ import annotations

import datetime as dt
import re
import shutil
import threading
import time
from pathlib import Path

import pytest
import uvicorn
from selenium import webdriver
from selenium.webdriver.chrome.service import Service

from app.service.main import create_app
from app.service.store import Store
from app.service.store.farm import beat
from app.service.store.models import utcnow
from tests.fixtures.service import free_port, make_settings, offline_client

STATIC = Path(__file__).resolve().parents[3] / "static"
CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
NO_CHROMIUM = "headless Chromium is absent: apt-get install chromium chromium-driver " \
    "(scripts/system-deps.sh installs them)"  # fmt: skip


def test_the_farm_page_is_served_and_linked(tmp_path):
    with offline_client(tmp_path) as c:
        assert 'href="farm.html"' in c.get("/").text
        page = c.get("/farm.html")
        assert page.status_code == 200 and "pickpoint farm" in page.text
        for asset in re.findall(r'(?:src|href)="([a-z]+\.(?:js|css))"', page.text):
            r = c.get("/" + asset)
            assert r.status_code == 200 and len(r.content) > 1000, asset
        spec = c.get("/api/v1/openapi.json").json()
    called = set(re.findall(r'api\("(/[^"?]*)', (STATIC / "farm.js").read_text()))
    assert called == {"/farm/cells"}
    assert all("/api/v1" + p in spec["paths"] for p in called)


def _other_cells(url: str) -> None:
    now = utcnow()
    t = max(now.replace(hour=0, minute=0, second=0, microsecond=0), now - dt.timedelta(minutes=5))
    north, south = Store.open(url, cell="north"), Store.open(url, cell="south")
    for outcome in ("picked", "picked", "picked", "dropped"):
        north.record_attempt(
            method="lr", outcome=outcome, started_at=t, finished_at=t + dt.timedelta(seconds=12)
        )
    beat(north, state="picking", version="t", rig="sim", url="http://10.1.2.3:8000",
         session_id=None, started_at=now)  # fmt: skip
    beat(south, state="idle", version="t", rig="real", url="javascript:alert(1)",
         session_id=None, started_at=now)  # fmt: skip
    north.close()
    south.close()


@pytest.mark.skipif(not (CHROMIUM and DRIVER), reason=NO_CHROMIUM)
def test_the_farm_page_lists_every_cell_in_a_browser(tmp_path):
    port = free_port()
    s = make_settings(tmp_path, port=port, cell_id="here", cell_url=f"http://127.0.0.1:{port}")
    _other_cells(s.database_url)
    here = Store.open(s.database_url, cell="here")
    here.record_attempt(method="lr", outcome="picked")
    here.close()
    server = uvicorn.Server(uvicorn.Config(create_app(s), port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(arg)
    driver = None
    try:
        while not server.started:
            assert thread.is_alive(), "the service did not start"
            time.sleep(0.05)
        driver = webdriver.Chrome(service=Service(DRIVER), options=opts)
        driver.get(f"http://127.0.0.1:{port}/farm.html")
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if driver.execute_script("return window.pickpoint.refreshes") >= 1:
                break
            time.sleep(0.1)
        rows = driver.execute_script(
            "return [...document.querySelectorAll('#cells tbody tr')].map(r => "
            "[r.dataset.cell, r.innerText, [...r.querySelectorAll('a')].map(a => a.href)])"
        )
        driver.get(f"http://127.0.0.1:{port}/")  # the cell's dashboard counts its own only
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            shown = driver.execute_script(
                "return [document.getElementById('cell').textContent, "
                "document.getElementById('n-picked').textContent, "
                "document.getElementById('n-failed').textContent]"
            )
            if shown[0] == "cell: here" and shown[1] != "0":  # both fetched
                break
            time.sleep(0.1)
    finally:
        if driver is not None:
            driver.quit()
        server.should_exit = True
        thread.join(10)
    by_cell = {cell: (text, links) for cell, text, links in rows}
    assert list(by_cell) == ["here", "north", "south"]
    here, north, south = by_cell["here"], by_cell["north"], by_cell["south"]
    assert "(this)" in here[0] and "idle" in here[0] and here[1] == [f"http://127.0.0.1:{port}/"]
    cols = north[0].split("\t")
    assert cols[1] == "picking" and cols[2] == "–" and cols[4:8] == ["3", "1", "75 %", "12.0 s"], (
        cols
    )
    assert north[1] == ["http://10.1.2.3:8000/"]
    assert south[1] == [] and "no PICKPOINT_CELL_URL" in south[0]  # javascript: is no link
    assert shown == ["cell: here", "1", "0"]  # not north's 3 picked and 1 dropped
