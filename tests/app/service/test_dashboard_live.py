"""The dashboard, the 3D scene and the recording on a live service over the simulated rig, as
an operator uses them: headless Chromium opens the dashboard, sees both cameras change and the
fruit rows appear, harvests one fruit with analytical, sees the attempt's outcome, presses
the emergency stop (Space); the browser counts the telemetry it gets while the job runs, a
viser client counts the scene's updates; then the session's .rrd is verified and read back.

Screenshots go to the test's temporary folder; their paths are printed (pytest -s shows them).
The rig runs on its own loopback address (127.0.0.89:1389), apart from every other rig.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx2 as httpx
import numpy as np
import pytest
import uvicorn
from selenium.common.exceptions import TimeoutException

from app.harvest.states import Outcome
from app.service.main import create_app
from app.views import names as N
from tests.fixtures.service import free_port, make_settings
from tests.fixtures.viser_client import count_updates, first_nodes, scene_nodes

RIG_HOST, RIG_PORT = "127.0.0.89", 1389
CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    not (CHROMIUM and DRIVER),
    reason="headless Chromium is absent: apt-get install chromium chromium-driver "
    "(scripts/system-deps.sh installs them)",
)

SIGNATURE_JS = """
const img = document.getElementById(arguments[0]);
if (!img || !img.naturalWidth) return null;
const c = document.createElement('canvas'); c.width = 64; c.height = 48;
const g = c.getContext('2d'); g.drawImage(img, 0, 0, 64, 48);
const d = g.getImageData(0, 0, 64, 48).data; let h = 0;
for (let i = 0; i < d.length; i += 4) h = (h * 31 + d[i] + 7 * d[i + 1] + 13 * d[i + 2]) >>> 0;
return h;
"""

# rows of a table as [data attribute, text] (read at once: the tables are redrawn live)
ROWS_JS = """
return [...document.querySelectorAll(arguments[0] + ' tbody tr')]
  .map(r => [r.dataset[arguments[1]] ?? null, r.innerText]);
"""


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from robot.sim.process import sim_rig

    log_file = tmp_path_factory.mktemp("rig") / "rig.log"
    with sim_rig("default", host=RIG_HOST, port=RIG_PORT, log_file=log_file) as r:
        yield r


@pytest.fixture(scope="module")
def service(rig, tmp_path_factory):
    """``(url, app, server, thread)``: the service with the 3D scene and recording on."""
    port = free_port()
    s = make_settings(
        tmp_path_factory.mktemp("dash"),
        rig="sim",
        rig_host=RIG_HOST,
        rig_port=RIG_PORT,
        port=port,
        scene=True,
        scene_port=0,
        record=True,
    )
    app = create_app(s)
    config = uvicorn.Config(app, port=port, log_level="warning", timeout_graceful_shutdown=5)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/api/v1/fruits").status_code == 200:
                break
        except httpx.TransportError:
            pass
        time.sleep(0.3)
    else:
        pytest.fail("the service did not produce a perception result within 90 s")
    yield url, app, server, thread
    server.should_exit = True
    thread.join(60)


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("screenshots")


def chrome(*, webgl: bool = False):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-dev-shm-usage",
        "--window-size=1600,1300",
    ):
        opts.add_argument(arg)
    if not webgl:  # the 3D view renders on the CPU here: keep its cost out of the timings
        opts.add_argument("--disable-3d-apis")
    return webdriver.Chrome(service=Service(DRIVER), options=opts)


@pytest.fixture(scope="module")
def browser(service):
    driver = chrome()
    driver.get(service[0] + "/")
    yield driver
    driver.quit()


# Keeps the first fruit-table row text with a "± reach" that the table ever showed (rows come
# and go at the table's 5 Hz redraw, as the arm camera looks at a fruit and away).
REACH_WATCH_JS = """
window.reachSeen = null;
const body = document.querySelector('#fruits tbody');
new MutationObserver(() => {
  const row = [...body.rows].find((r) => r.textContent.includes('±'));
  if (row && !window.reachSeen) window.reachSeen = row.textContent;
}).observe(body, {childList: true, subtree: true, characterData: true});
"""


def wait_for(predicate, timeout: float, what: str, period: float = 0.25):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


def snap(driver, shots: Path, name: str) -> None:
    path = shots / f"{name}.png"
    driver.save_screenshot(str(path))
    print(f"\nscreenshot: {path}")


def test_the_dashboard_shows_both_cameras_live_and_the_fruit(service, browser, shots):
    d = browser
    wait_for(lambda: d.execute_script("return pickpoint.stats.wsOpen"), 20, "the WebSocket")
    for cam in ("cam-fixed", "cam-eih"):
        first = wait_for(lambda c=cam: d.execute_script(SIGNATURE_JS, c), 30, f"{cam}'s image")
        wait_for(
            lambda c=cam, f=first: d.execute_script(SIGNATURE_JS, c) not in (None, f),
            30,
            f"{cam}'s image to change",
        )
    rows = wait_for(lambda: d.execute_script(ROWS_JS, "#fruits", "fruitId"), 20, "fruit rows")
    fruit_id, text = rows[0]
    assert fruit_id is not None and text.startswith(f"#{fruit_id}")
    assert "," in text  # C_fix as x, y, z in mm
    header = d.find_element("css selector", "#fruits thead").text
    assert "G sphere_fit" in header and "G shape_fit" in header and "spread" in header
    port = httpx.get(service[0] + "/api/v1/scene").json()["port"]
    assert d.find_element("id", "scene").get_attribute("src").endswith(f":{port}/")
    assert "ok" in d.find_element("id", "health").text
    assert d.find_element("id", "estop").is_displayed()
    snap(d, shots, "1-dashboard")


@pytest.mark.slow  # half a minute or more: CI runs it in `make test-slow`
def test_a_harvest_started_in_the_dashboard_shows_its_outcome_and_the_ui_keeps_up(
    service, rig, browser, shots
):
    from selenium.webdriver.support.ui import Select

    from robot.sim.client import Mocap

    url, app, _, _ = service
    d = browser
    rig.channel.reset_fruit()
    time.sleep(1.0)
    truth = np.array(next(f["centre"] for f in Mocap(rig.channel).fruits() if f["id"] == 5))
    seen = [f for f in httpx.get(url + "/api/v1/fruits").json()["fruits"] if f["c_fix"]]
    fid = min(seen, key=lambda f: np.linalg.norm(np.subtract(f["c_fix"], truth)))["id"]
    wait_for(
        lambda: (
            str(fid)
            in [o.get_attribute("value") for o in Select(d.find_element("id", "fruit")).options]
        ),
        10,
        f"fruit {fid} in the fruit list",
    )
    Select(d.find_element("id", "method")).select_by_value("analytical")  # see test_harvest
    Select(d.find_element("id", "fruit")).select_by_value(str(fid))
    # (from home the arm camera sees no fruit, so no G: the table shows them during the job)
    d.execute_script(REACH_WATCH_JS)
    # a viser client connected from before the start sees each fruit's G per method, drawn
    # while the arm camera looks at the fruit (a moment, on a loaded machine)
    scene = app.state.runtime.scene
    g_nodes: list[list[str]] = []
    watching = threading.Event()
    watcher = threading.Thread(
        target=lambda: g_nodes.append(
            first_nodes(scene.port, "/G/sphere_fit", seconds=120, ready=watching)
        )
    )
    watcher.start()
    assert watching.wait(10), "the scene's client got no backlog"
    d.find_element("id", "start").click()
    wait_for(lambda: app.state.runtime.jobs.running, 10, "the job to start")

    # while the job runs: what the browser receives, what a viser client receives
    viser_updates: list[int] = []
    counter = threading.Thread(
        target=lambda: viser_updates.append(
            count_updates(scene.port, N.viser_name(N.TCP), seconds=5.0)
        )
    )
    s0 = d.execute_script("return {t: performance.now(), ...pickpoint.stats}")
    counter.start()
    time.sleep(5.0)
    s1 = d.execute_script("return {t: performance.now(), ...pickpoint.stats}")
    counter.join(30)
    seconds = (s1["t"] - s0["t"]) / 1000
    telemetry_hz = (s1["telemetryTotal"] - s0["telemetryTotal"]) / seconds
    redraw_hz = (s1["rendersTotal"] - s0["rendersTotal"]) / seconds
    scene_hz = scene.rate.hz
    viser_hz = viser_updates[0] / 2 / 5.0  # orientation + position per redraw of a moving TCP
    print(
        f"\nUI during the job: telemetry {telemetry_hz:.1f} Hz, dashboard redraws "
        f"{redraw_hz:.1f} Hz; 3D scene redraws {scene_hz:.1f} Hz, TCP updates at a viser "
        f"client {viser_hz:.1f} Hz"
    )
    assert telemetry_hz >= 10 and redraw_hz >= 10, (telemetry_hz, redraw_hz)
    # the 3D scene keeps moving; its rate (15 Hz asked, ≥ 10 measured on a quiet machine) dips
    # below 10 on a machine running the whole suite with two rigs, so here only "it is live"
    assert scene_hz >= 5 and viser_hz >= 4, (scene_hz, viser_hz)
    snap(d, shots, "2-harvesting")
    watcher.join(130)
    assert g_nodes and g_nodes[0], "no fruit's G by sphere_fit reached the 3D scene's client"
    print(f"\n3D scene during the job: {g_nodes[0]}")

    def ended_attempts():  # an attempt is listed "started" from before its first motion
        rows = d.execute_script(ROWS_JS, "#attempts", "outcome")
        return [r for r in rows if r[0] != "started"]

    outcome, text = wait_for(
        ended_attempts, 300, "the attempt's outcome in the dashboard", period=1.0
    )[0]
    assert outcome in {o.value for o in Outcome}
    print(f"\nattempt outcome shown: {outcome} ({text})")
    # shape_fit's G came with how far off it may be: its 95 % region's longest semi-axis
    reach = d.execute_script("return window.reachSeen")
    assert reach and re.search(r"±\d+\.\d", reach), reach
    wait_for(lambda: not app.state.runtime.jobs.running, 120, "the job to end", period=1.0)
    wait_for(
        lambda: d.find_element("id", "job").get_attribute("data-status") == "done", 10, "job done"
    )
    assert (
        int(d.find_element("id", "n-picked").text) + int(d.find_element("id", "n-failed").text) >= 1
    )
    snap(d, shots, "3-outcome")


def test_space_is_the_emergency_stop(browser, shots):
    from selenium.webdriver.common.keys import Keys

    d = browser
    d.find_element("tag name", "body").send_keys(Keys.SPACE)
    wait_for(lambda: "arm.stopped" in d.find_element("id", "events").text, 10, "the stop's event")
    assert "EMERGENCY STOP: ok" in d.find_element("id", "toast").text
    snap(d, shots, "4-stopped")


def test_a_viser_client_finds_the_live_scene(service, shots):
    app = service[1]
    port = app.state.runtime.scene.port
    nodes = scene_nodes(port)
    want = {
        N.viser_name(p)
        for p in (
            N.robot_link("link0"),
            N.robot_link("link7"),
            N.robot_link("hand"),
            N.robot_link("leftfinger"),
            N.robot_link("rightfinger"),
            N.camera_image("fix"),
            N.camera_image("eih"),
            N.TCP,
            N.PREGRASP,
            N.GRASP,
        )
    }
    assert not want - nodes.keys(), sorted(want - nodes.keys())
    surface = [n for n in nodes if n.endswith("/surface_fix")]
    truth = [n for n in nodes if n.endswith("/truth")]
    assert surface and truth, [n for n in sorted(nodes) if n.startswith("/world/fruits")]
    if not os.environ.get("PICKPOINT_SCENE_SCREENSHOT"):
        return  # software WebGL takes up to two minutes for one picture: an opt-in artefact
    d = chrome(webgl=True)  # one picture of the 3D scene itself
    try:
        d.get(f"http://127.0.0.1:{port}/")
        time.sleep(8.0)
        try:  # an artefact only: software WebGL can take longer than the driver waits
            snap(d, shots, "5-scene")
        except TimeoutException as e:
            print(f"\nno screenshot of the 3D scene (the renderer was too slow): {e.msg}")
    finally:
        d.quit()


@pytest.mark.slow  # the harvest's record: with the test before it, in `make test-slow`
def test_the_session_recording_verifies_and_holds_the_harvest(service, browser):
    from rerun.chunk import RrdReader

    url, app, server, thread = service
    path = app.state.runtime.recording.path
    # a stop of its own (the space-bar test before it is not in `make test-slow`'s selection)
    assert httpx.post(url + "/api/v1/stop", timeout=30).status_code == 200
    time.sleep(1.0)  # the recorder takes the event
    browser.get("about:blank")  # its streams and WebSocket end
    server.should_exit = True  # the service's end closes the recording
    thread.join(60)
    assert not thread.is_alive(), "the service did not stop within 60 s"
    rerun = Path(sys.executable).with_name("rerun")
    r = subprocess.run([str(rerun), "rrd", "verify", str(path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    entities, timelines, logs = set(), set(), []
    for chunk in RrdReader(path).stream():
        entities.add(chunk.entity_path.lstrip("/"))
        timelines |= set(chunk.timeline_names)
        if chunk.entity_path.lstrip("/") == N.HARVEST_LOG:
            logs.append(str(chunk.to_record_batch()))
    assert {"capture_time", "perception_seq", "robot_time"} <= timelines
    assert {N.camera_rgb("fix"), N.camera_rgb("eih"), N.camera_depth("fix"), N.TCP} <= entities
    assert {N.robot_link("link4"), N.PREGRASP, N.joint_series(3)} <= entities
    assert [e for e in entities if e.endswith("/G/sphere_fit")]
    assert [e for e in entities if e.endswith("/G/shape_fit/region_95")]  # its uncertainty
    assert [e for e in entities if e.endswith("/truth")]
    text = " ".join(logs)
    assert "attempt with analytical" in text and "EMERGENCY STOP" in text
    print(f"\nrecording: {path} ({path.stat().st_size / 1e6:.1f} MB)")


def test_a_command_recording_holds_the_rigs_cameras_truth_and_progress(rig, tmp_path):
    """What collect/trial/calibrate record (by default), beside a run on this rig."""
    from rerun.chunk import RrdReader

    from app.views.command_recording import record_command

    with record_command("collect", RIG_HOST, RIG_PORT, tmp_path) as rec:
        rec.text("collect: 1/2 samples")
        time.sleep(3.0)
    entities = {c.entity_path.lstrip("/") for c in RrdReader(rec.path).stream()}
    assert {N.camera_rgb("fix"), N.camera_rgb("eih"), N.camera("fix"), N.EVENTS_LOG} <= entities
    assert [e for e in entities if e.endswith("/truth")]
    # the arm, from the joints the rig reports: its links, the TCP, the arm camera on it
    want = {N.joint_series(0), N.joint_series(6), N.robot_link("link7"), N.TCP, N.camera("eih")}
    assert {p.lstrip("/") for p in want} <= entities, sorted(want - entities)
    r = subprocess.run(
        [str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(rec.path)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stdout + r.stderr
