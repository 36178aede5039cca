"""`phirl label` driven in a real headless browser (Debian's chromium through chromedriver).

Without chromium and chromedriver (or, for the Lift frames, MuJoCo's OSMesa backend) these tests skip
with one line, unless PHIRL_REQUIRE_BROWSER is set (`.ci/run` sets it after installing them), when they
fail instead.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes.util
import io
import os
import queue
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from phirl_gym.data import load_annotations
from phirl_gym.data.annotate import equal_boundaries

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
WAIT = 180  # seconds; generous, since CI runs other tests (and trainings) beside these


def require(present: bool, reason: str) -> None:
    """Skip without ``present``, or fail where the packages must be there (PHIRL_REQUIRE_BROWSER)."""
    if not present:
        if os.environ.get("PHIRL_REQUIRE_BROWSER"):
            pytest.fail(reason)
        pytest.skip(reason)


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    require(
        bool(CHROMIUM and DRIVER),
        "chromium or chromedriver not found (Debian: apt-get install chromium chromium-driver)",
    )
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1400,900"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(DRIVER), options=options)
    yield driver
    driver.quit()


@contextlib.contextmanager
def label_server(dataset: Path, out: Path, *args: str) -> Iterator[str]:
    """``phirl label`` in a subprocess; yields the address it prints."""
    command = [sys.executable, "-m", "phirl_gym.cli", "label", "--dataset", str(dataset), "--out", str(out)]
    env = {**os.environ, "XDG_CACHE_HOME": str(out.parent / "cache")}
    proc = subprocess.Popen(
        [*command, "--no-browser", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    try:
        while True:
            line = lines.get(timeout=WAIT)
            if "open http://" in line:
                yield line.split("open ")[1].split()[0]
                return
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def wait_for(driver, condition, what: str):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, WAIT).until(lambda d: condition(d), message=f"waiting for {what}")


def frame_shown(driver) -> bool:
    return driver.execute_script(
        "const f = document.getElementById('frame'); return f.complete && f.naturalWidth > 0"
    )


def text(driver, element_id: str) -> str:
    return driver.find_element("id", element_id).text


def enter_values(driver, values) -> None:
    """Type each value into its boundary's number field, Enter moving to the next."""
    from selenium.webdriver.common.keys import Keys

    driver.find_elements("css selector", ".value-number")[0].click()
    for value in values:
        driver.switch_to.active_element.send_keys(str(value), Keys.ENTER)


def save(driver, expect: str) -> str:
    driver.find_element("id", "save").click()
    wait_for(driver, lambda d: expect in text(d, "message"), f"'{expect}' in the message")
    return driver.find_element("id", "message").get_attribute("class")


@pytest.fixture(scope="module")
def pointlift(tmp_path_factory) -> Path:
    from phirl_gym.data.collect import collect

    path = tmp_path_factory.mktemp("browser") / "pl.hdf5"
    collect("pointlift", "mh", path, n_demos=12, seed=3, progress=False)
    return path


def test_a_person_labels_demos_with_the_keyboard_and_training_accepts_the_file(browser, pointlift, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    from phirl_gym.cli import main
    from phirl_gym.expert import load_demonstrations

    out = tmp_path / "ann.json"
    demos = "--demos", "demo_0,demo_1", "--segments", "4", "--annotator", "alice"
    with label_server(pointlift, out, *demos) as url:
        browser.get(url)
        wait_for(browser, frame_shown, "the first frame")
        assert text(browser, "demo-name") == "demo_0" and text(browser, "frame-index").startswith("0 / ")
        keys = ActionChains(browser)
        keys.send_keys(Keys.ARROW_RIGHT, Keys.ARROW_RIGHT, Keys.ARROW_RIGHT).perform()
        assert text(browser, "frame-index").startswith("3 / ")
        keys.key_down(Keys.SHIFT).send_keys(Keys.ARROW_RIGHT).key_up(Keys.SHIFT).send_keys(
            Keys.ARROW_LEFT
        ).perform()
        assert text(browser, "frame-index").startswith("12 / ")
        wait_for(browser, frame_shown, "frame 12")

        enter_values(browser, [0, 15, 40.5, 70, 100])
        last = int(text(browser, "frame-index").split(" / ")[1])
        assert text(browser, "frame-index").startswith(f"{last} / ")  # the last field showed the last state
        assert save(browser, "saved demo_0") == "ok"
        labels = load_annotations(out)["demo_0"]
        assert labels.labels == {"alice": [0, 15, 40.5, 70, 100]}
        assert labels.boundaries().tolist() == equal_boundaries(last, 4).tolist()

        wait_for(browser, lambda d: text(d, "demo-name") == "demo_1", "the next demo")
        ActionChains(browser).send_keys(Keys.ARROW_RIGHT).perform()  # the arrows step the new demo at once
        assert text(browser, "frame-index").startswith("1 / ")
        before = out.read_bytes()
        enter_values(browser, [0, 150, 50, 80, 100])
        assert save(browser, "[1]: 150.0 outside [0, 100]") == "error"
        assert out.read_bytes() == before

        name = browser.find_element("id", "annotator")
        name.clear()
        name.send_keys("bob")
        browser.find_element("css selector", "li[data-demo='demo_0']").click()
        wait_for(browser, lambda d: text(d, "demo-name") == "demo_0", "demo_0 again")
        enter_values(browser, [0, 25, 40.5, 60, 90])
        save(browser, "saved demo_0")
        assert "done by alice, bob" in browser.find_element("css selector", "li[data-demo='demo_0']").text
        browser.find_element("id", "agreement-toggle").click()
        wait_for(browser, lambda d: "demo_0" in text(d, "agreement-rows"), "the agreement table")
        assert (
            text(browser, "agreement-rows") == "demo_0 alice, bob 6 0 10 0 10 10"
        )  # |differences|, their mean

    stored = load_annotations(out)["demo_0"].labels
    assert stored == {"alice": [0, 15, 40.5, 70, 100], "bob": [0, 25, 40.5, 60, 90]}
    run = tmp_path / "run"
    args = ["--env", "pointlift", "--dataset", str(pointlift), "--annotations", str(out), "--out", str(run)]
    assert main(["train", *args, "--timesteps", "300", "--eval-every", "0", "--no-progress"]) == 0
    rounds = list(csv.DictReader((run / "metrics.csv").open()))
    assert rounds and all(float(r["n_shape_steps"]) > 0 for r in rounds)  # shaped on the labelled demo
    (demo,) = load_demonstrations("phirl_gym/PointLift-v0", pointlift, out).annotated
    np.testing.assert_allclose(demo.arrays()[2], [0, 20, 40.5, 65, 95])  # the two annotators' mean


@pytest.mark.slow
def test_a_lift_demo_shows_the_robot_and_the_cube(browser, tmp_path):
    from phirl_gym.data.collect import collect

    gl = "MUJOCO_GL" in os.environ or ctypes.util.find_library("OSMesa") is not None
    require(
        gl, "no OpenGL for Lift frames: MUJOCO_GL unset and no libOSMesa (Debian: apt-get install libosmesa6)"
    )
    dataset = tmp_path / "lift.hdf5"
    collect("lift", "ph", dataset, n_demos=1, seed=0, progress=False)
    with label_server(dataset, tmp_path / "ann.json") as url:
        browser.get(url)
        wait_for(browser, frame_shown, "the first Lift frame")
        assert browser.execute_script("return document.getElementById('frame').naturalWidth") == 512
        shot = tmp_path / "label_lift.png"
        browser.save_screenshot(str(shot))
        frame = np.asarray(Image.open(io.BytesIO(browser.find_element("id", "frame").screenshot_as_png)))[
            ..., :3
        ]
    where = os.environ.get("PHIRL_SCREENSHOT_DIR")
    if where:
        shutil.copy(shot, Path(where) / "label_lift.png")
    print(f"screenshot: {shot}")
    red = (frame[..., 0] > 120) & (frame[..., 1] < 60) & (frame[..., 2] < 60)  # the cube
    assert red.sum() > 50 and frame.std() > 30
    assert not (tmp_path / "ann.json").exists()  # nothing saved, nothing written
