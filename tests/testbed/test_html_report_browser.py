"""index.html of a small run, opened from disk in headless Chromium (Debian's chromium + chromium-driver,
driven by Selenium): one table row per forecaster, the episode filter works, the videos decode
(readyState >= 2), and a screenshot. Skipped, with the reason, only where Chromium or chromedriver is
not installed (.ci/run installs them with apt-get).

Also a script: ``python tests/testbed/test_html_report_browser.py RUN_DIR/index.html OUT.png`` takes the
README's screenshot of a real run the same way.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import pytest

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "circle_crossing.py"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--window-size=1400,1000")


def chromium():
    """A Selenium driver for the system Chromium, or a skip naming what is missing."""
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install -e '.[dev]')")
    from selenium.webdriver.chrome.service import Service

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not browser or not driver:
        pytest.skip("Chromium or chromedriver not found: apt-get install chromium chromium-driver (.ci/run does)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = browser
    for flag in FLAGS:
        opts.add_argument(flag)
    opts.add_argument("--user-data-dir=" + tempfile.mkdtemp(prefix="loopcast-chromium-"))
    return webdriver.Chrome(service=Service(driver), options=opts)


def wait_for(driver, script: str, timeout_s: float = 20.0):
    """Poll a JavaScript expression until it is truthy; returns its last value."""
    deadline = time.time() + timeout_s
    value = None
    while time.time() < deadline:
        value = driver.execute_script("return " + script)
        if value:
            return value
        time.sleep(0.2)
    return value


def screenshot(driver, index: Path, out_png: Path) -> None:
    """A full-page screenshot of the page (the window is grown to the page height, at most 4000 px), with
    the videos shown two thirds of the way in (where the worst episodes have their contacts, more often than at t=0)."""
    driver.get(index.resolve().as_uri())
    wait_for(driver, "Array.from(document.querySelectorAll('video')).every(v => v.readyState >= 2)")
    driver.execute_script("document.querySelectorAll('video').forEach(v => { v.currentTime = v.duration * 0.67; })")
    wait_for(driver, "Array.from(document.querySelectorAll('video')).every(v => !v.seeking && v.readyState >= 2)")
    height = min(int(driver.execute_script("return document.body.scrollHeight")) + 40, 4000)
    driver.set_window_size(1400, height)
    time.sleep(0.5)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    driver.save_screenshot(str(out_png))


def test_index_html_in_headless_chromium(tmp_path):
    from testbed.cli import RunOptions, run_sweep_files

    driver = chromium()
    try:
        out = tmp_path / "run"
        run_sweep_files([str(SCENARIO)], RunOptions(forecasters=("static", "cv"), episodes=2, out=str(out), progress=False,
                                                    print_table=False, videos=1))
        driver.get((out / "index.html").resolve().as_uri())
        names = driver.execute_script("return Array.from(document.querySelectorAll('#sidebyside tbody tr'))"
                                      ".map(tr => tr.cells[0].textContent)")
        assert names == ["static", "cv"]
        visible = "Array.from(document.querySelectorAll('#episodes tbody tr')).filter(tr => tr.style.display !== 'none')"
        assert driver.execute_script(f"return {visible}.length") == 4
        driver.execute_script("var s = document.getElementById('f-forecaster'); s.value = 'cv';"
                              "s.dispatchEvent(new Event('change'))")
        shown = driver.execute_script(f"return {visible}.map(tr => tr.getAttribute('data-forecaster'))")
        assert shown == ["cv", "cv"]
        assert "2 of 4 episodes" in driver.find_element("id", "shown-count").text
        n_videos = driver.execute_script("return document.querySelectorAll('video').length")
        assert n_videos >= 2
        ready = wait_for(driver, "Array.from(document.querySelectorAll('video')).filter(v => v.readyState >= 2).length")
        errors = driver.execute_script("return Array.from(document.querySelectorAll('video')).map(v => v.error && v.error.code)")
        assert ready and ready >= 1, f"no video decoded in Chromium (media errors: {errors})"
        driver.execute_script("document.querySelector('button.playall').click()")
        assert wait_for(driver, "document.querySelector('video').currentTime > 0.3", 10.0), "the video does not play"
        # sorting: clicking 'min dist m' orders the episodes by ascending distance
        driver.execute_script("var s = document.getElementById('f-forecaster'); s.value = '';"
                              "s.dispatchEvent(new Event('change'))")
        header = driver.find_element("xpath", "//table[@id='episodes']//th[text()='min dist m']")
        header.click()
        d = driver.execute_script("return Array.from(document.querySelectorAll('#episodes tbody tr'))"
                                  ".map(tr => parseFloat(tr.cells[6].getAttribute('data-sort')))")
        assert d == sorted(d)
        screenshot(driver, out / "index.html", tmp_path / "report_screenshot.png")
        assert (tmp_path / "report_screenshot.png").stat().st_size > 10_000
    finally:
        driver.quit()


if __name__ == "__main__":
    drv = chromium()
    try:
        screenshot(drv, Path(sys.argv[1]), Path(sys.argv[2]))
    finally:
        drv.quit()
