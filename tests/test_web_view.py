"""The live browser view (`--view web`): the handoff never blocks the loop, the server streams
server-sent events, and in a real headless Chromium the page shows values that move, for
`ankle deploy` and `ankle emulate`. The deploy's page is saved as a screenshot, into
docs/figures/ (README's) only when ANKLE_SAVE_FIGURES=1, so a test run leaves the checkout
as it was."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from hardware.hardware_config import ViewConfig
from hardware.web_view import ViewSnapshot, WebView
from tests.conftest import ROOT

CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")
README_FIGURE = ROOT / "docs" / "figures" / "deploy_web_view.png"
QUICK = ["--set", "sensing.force_model.epochs=50"]


def snapshot(k: int) -> ViewSnapshot:
    return ViewSnapshot(
        "deploy", 0.01 * k, 100.0 + k, 50.0, "foot-flat", 10.0, 157.5, False, 100.0, 0, 0, 0, 0
    )


def test_publishing_never_waits_and_the_stream_carries_the_newest_snapshot():
    view = WebView(ViewConfig(port=0, update_hz=50.0))
    try:
        snapshots = [snapshot(k) for k in range(20_000)]
        for snap in snapshots:
            view.publish(snap)
        # the mechanism, not its speed: a reference swap (no queue to fill, no copy)
        assert view._latest == (20_000, snapshots[-1]) and view._latest[1] is snapshots[-1]
        state = json.loads(urllib.request.urlopen(view.url + "state", timeout=5).read())
        assert state["force_rear_N"] == 100.0 + 19_999 and state["valve_deg"] == 157.5
        with urllib.request.urlopen(view.url + "events", timeout=5) as stream:
            assert stream.headers["Content-Type"] == "text/event-stream"
            line = stream.readline().decode()
            assert line.startswith("data: ")
            first = json.loads(line[6:])
            assert first["force_rear_N"] == 100.0 + 19_999 and first["view_skipped"] == 19_999
            view.publish(snapshot(30_000))
            stream.readline()  # the blank line ending the event
            second = json.loads(stream.readline().decode()[6:])
            assert second["force_rear_N"] == 30_100.0
        page = urllib.request.urlopen(view.url, timeout=5).read().decode()
        assert 'new EventSource("/events")' in page and "__HISTORY_S__" not in page
        assert urllib.request.urlopen(view.url + "state", timeout=5).status == 200
    finally:
        view.close()


def _get(view: WebView, path: str, host: str | None) -> tuple[int, bytes]:
    """A GET on the view with this Host header (None: none sent), as a rebinding page sends it."""
    import http.client

    address, port = view.server.server_address[:2]
    conn = http.client.HTTPConnection(address, port, timeout=5)
    try:
        conn.putrequest("GET", path, skip_host=True)
        if host is not None:
            conn.putheader("Host", host)
        conn.endheaders()
        reply = conn.getresponse()
        return reply.status, reply.read()
    finally:
        conn.close()


@pytest.mark.parametrize("bind", ["127.0.0.1", "localhost", "::1"])
def test_a_request_naming_another_host_is_refused(bind):
    """DNS rebinding: a hostile name resolved to the loopback address reaches the port, but its
    Host header names the hostile name; only the addresses the view listens on are served."""
    view = WebView(ViewConfig(host=bind, port=0))
    try:
        view.publish(snapshot(1))
        port = view.server.server_address[1]
        good = {"127.0.0.1": [f"127.0.0.1:{port}"], "localhost": [f"localhost:{port}", f"127.0.0.1:{port}"]}
        for host in good.get(bind, [f"[::1]:{port}"]):
            status, body = _get(view, "/state", host)
            assert status == 200 and json.loads(body)["force_rear_N"] == 101.0, host
        bad = ["evil.example:80", f"evil.example:{port}", f"127.0.0.1:{port + 1}", "127.0.0.1", "", None]
        for host in bad:
            for path in ("/", "/state", "/events"):
                status, body = _get(view, path, host)
                assert status == 403 and b"force_rear_N" not in body, (host, path)
        assert view.refused_hosts == 3 * len(bad)
    finally:
        view.close()


def test_a_busy_port_is_named_in_one_line():
    from hardware.web_view import web_view

    first = WebView(ViewConfig(port=0))
    try:
        taken = first.server.server_address[1]
        busy = pytest.raises(OSError, match=f"cannot listen on 127.0.0.1:{taken}.*--view-port 0")
        with busy, web_view(ViewConfig(), "web", taken):
            pass
    finally:
        first.close()


def _browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--window-size=1000,860",
    ):
        options.add_argument(flag)
    return options, Service(executable_path=CHROMEDRIVER)


def _ankle(*args: str) -> subprocess.Popen:
    """`ankle ARGS` in its own process, stdout and stderr piped."""
    cmd = [sys.executable, "-m", "ankle.cli", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _view_url(proc: subprocess.Popen, timeout_s: float = 120.0) -> str:
    """The page's address, from the command's stderr line `live view on URL`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            raise AssertionError(f"the command ended before serving the view (exit {proc.wait()})")
        found = re.search(r"live view on (http://127\.0\.0\.1:\d+/)", line)
        if found:
            return found.group(1)
    raise AssertionError("no live view line")


def _watch(url: str, tmp_path: Path, screenshot: Path | None = None) -> dict[str, list[str]]:
    """Load the page in headless Chromium, read the shown values twice, 1.5 s apart."""
    from selenium import webdriver

    options, service = _browser()
    options.add_argument(f"--user-data-dir={tmp_path / 'chromium-profile'}")
    driver = webdriver.Chrome(options=options, service=service)
    ids = ("force-rear", "force-fore", "stance", "valve", "servo", "rate", "state", "updates", "drops")
    try:
        driver.get(url)
        seen: dict[str, list[str]] = {i: [] for i in ids}
        for _ in range(2):
            deadline = time.monotonic() + 20
            while driver.find_element("id", "updates").text in ("0", "") and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(1.5)
            for i in ids:
                seen[i].append(driver.find_element("id", i).text)
        if screenshot is not None:
            tmp = screenshot.with_suffix(".tmp.png")
            driver.save_screenshot(str(tmp))
            os.replace(tmp, screenshot)
        return seen
    finally:
        driver.quit()


needs_chromium = pytest.mark.skipif(
    not (CHROMIUM and CHROMEDRIVER),
    reason="needs Debian's chromium and chromium-driver (scripts/system-packages.sh)",
)


@pytest.mark.slow
@needs_chromium
def test_deploy_view_in_headless_chromium(tmp_path):
    from hardware.emulator import spawn_emulator

    subprocess.run(
        [sys.executable, "-m", "ankle.cli", "emulate", "--make-force-models", *QUICK],
        check=True,
        capture_output=True,
        cwd=ROOT,
    )
    emulator, ports = spawn_emulator(30.0, tmp_path, ["--clock-from-first-command", *QUICK])
    deploy = _ankle(
        "deploy",
        "--view",
        "web",
        "--view-port",
        "0",
        "--quiet",
        "--sensor-port",
        ports["sensor_port"],
        "--servo-port",
        ports["servo_port"],
        "--duration",
        "20",
        "--log",
        str(tmp_path / "log.csv"),
        *QUICK,
    )
    try:
        url = _view_url(deploy)
        figure = README_FIGURE if os.environ.get("ANKLE_SAVE_FIGURES") == "1" else tmp_path / "web_view.png"
        seen = _watch(url, tmp_path, figure)
    finally:
        deploy.terminate()
        deploy.wait(timeout=30)
        emulator.terminate()
        emulator.wait(timeout=30)
    assert int(seen["updates"][1]) > int(seen["updates"][0]) > 0  # events keep coming
    assert seen["force-rear"] != ["-", "-"] and len(set(seen["force-rear"] + seen["force-fore"])) > 1
    assert all(
        s in ("no-contact", "heel-strike", "foot-flat", "dorsiflexion", "toe-off") for s in seen["stance"]
    )
    assert all(0.0 <= float(v) <= 270.0 for v in seen["valve"]) and all(
        -60 <= float(v) <= 60 for v in seen["servo"]
    )
    assert float(seen["rate"][1]) > 50  # the loop's cycles per second
    assert figure.stat().st_size > 20_000


@pytest.mark.slow
@needs_chromium
def test_emulator_view_in_headless_chromium(tmp_path):
    emulate = _ankle(
        "emulate",
        "--view",
        "web",
        "--view-port",
        "0",
        "--duration",
        "15",
        "--link-dir",
        str(tmp_path / "links"),
    )
    try:
        seen = _watch(_view_url(emulate), tmp_path)
    finally:
        emulate.terminate()
        emulate.wait(timeout=30)
    assert int(seen["updates"][1]) > int(seen["updates"][0]) > 0
    assert (
        float(seen["force-rear"][0]) != float(seen["force-rear"][1])
        or seen["force-fore"][0] != seen["force-fore"][1]
    )
    assert seen["state"][1] == "SAFE setting"  # no deployer: the servo board's command timeout
    assert 90 < float(seen["rate"][1]) < 110  # frames per second


def test_the_page_names_its_rows_in_words_and_the_favicon_is_no_404():
    view = WebView(ViewConfig(port=0, update_hz=20.0))
    try:
        page = urllib.request.urlopen(view.url, timeout=5).read().decode()
        assert "snapshots skipped" not in page and "states between redraws (not drawn)" in page
        assert "the page redraws at 20 Hz" in page and "__UPDATE_HZ__" not in page
        assert '<link rel="icon" href="data:,">' in page  # no request for /favicon.ico
        with urllib.request.urlopen(view.url + "favicon.ico", timeout=5) as reply:
            assert reply.status == 204  # a browser that asks anyway gets no error
    finally:
        view.close()


def test_the_terminal_line_never_shows_minus_zero():
    line = ViewSnapshot("deploy", 0.0, -0.3, -0.49, "no-contact", 0.0, 0.0, False, 100.0, 0, 0, 0, 0).line()
    assert "-0" not in line and "rear      0 N  fore      0 N" in line


@pytest.mark.slow
@needs_chromium
def test_the_emulator_page_in_chromium_fills_its_chart_and_shows_only_its_rows(tmp_path):
    """The page as served (no deploy or emulator process): an emulator snapshot with -0.3 N
    shows 0 N, relabels the loop rows for the emulator and hides the deployer's start-up
    backlog; the force chart spans its card."""
    from selenium import webdriver

    view = WebView(ViewConfig(port=0, update_hz=20.0))
    options, service = _browser()
    options.add_argument(f"--user-data-dir={tmp_path / 'chromium-profile'}")
    driver = webdriver.Chrome(options=options, service=service)
    try:
        for k in range(3):
            view.publish(ViewSnapshot("emulate", 0.1 * k, -0.3, 400.0 + k, "toe-off", -0.02, 0.0, False,
                                      100.0, 0, 0, 0, 0))
            time.sleep(0.1)
        driver.get(view.url)
        deadline = time.monotonic() + 20
        while driver.find_element("id", "updates").text in ("0", "") and time.monotonic() < deadline:
            time.sleep(0.1)
        view.publish(ViewSnapshot("emulate", 1.0, -0.3, 410.0, "toe-off", -0.02, 0.0, False, 100.0, *[0] * 4))
        time.sleep(0.5)
        shown = ("rear-text", "force-rear", "servo", "misses-label")
        text = {i: driver.find_element("id", i).text for i in shown}
        assert text == dict(zip(shown, ("0 N", "0", "+0.0", "frames sent late")))
        assert not driver.find_element("id", "backlog-row").is_displayed()
        card = driver.execute_script("return $('plot').parentElement.clientWidth")
        chart = driver.execute_script("return $('plot').width")
        assert chart > 0.85 * card  # not a fixed 600 px in a wide card
    finally:
        driver.quit()
        view.close()
