"""``index.html`` (rfstudy.study.site), opened in a real headless browser: Debian's ``chromium``
driven by Selenium through ``chromium-driver``, both by path (nothing is downloaded). Every image
loads and every link resolves. ``.ci/run`` installs the browser; elsewhere the test is skipped
unless ``RFSTUDY_BROWSER=required`` (which ``.ci/run`` sets, so CI always runs it)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

REPO = Path(__file__).resolve().parent.parent
CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")


def _browser():
    if not (CHROMIUM and DRIVER):
        if os.environ.get("RFSTUDY_BROWSER") == "required":
            pytest.fail("RFSTUDY_BROWSER=required but chromium / chromedriver are not installed")
        pytest.skip("no chromium / chromedriver (apt install chromium chromium-driver)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--allow-file-access-from-files",
                "--disable-gpu", "--no-first-run", "--disable-extensions"):
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A ci results folder of two notebooks, made by the real command (its index.html included)."""
    out = tmp_path_factory.mktemp("site")
    res = subprocess.run([sys.executable, "-m", "rfstudy", "regenerate", "--profile", "ci", "--only", "01b",
                          "--only", "03", "--out", str(out), "--executor", "sequential"],
                         capture_output=True, text=True, cwd=REPO, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return out


def test_the_report_shows_every_figure_and_every_link_resolves_in_a_browser(results):
    from rfstudy.study.notebooks import NOTEBOOKS

    index = results / "index.html"
    assert index.is_file()
    driver = _browser()
    try:
        driver.get(index.as_uri())
        images = driver.find_elements("css selector", "img")
        want = [s for nb in NOTEBOOKS if nb.name.startswith(("01b", "03")) for s in nb.figures]
        assert sorted(i.get_attribute("alt") for i in images) == sorted(want)
        for img in images:     # loaded and decoded by the browser, not only present
            ok = driver.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 0", img)
            assert ok, img.get_attribute("src")
        links = [a.get_attribute("href") for a in driver.find_elements("css selector", "a")]
        assert any(h.endswith(".ipynb") for h in links) and any("/tables/" in h for h in links)
        for href in links:
            url = urlparse(href)
            if url.scheme == "file":
                assert Path(unquote(url.path)).is_file(), href
            else:
                assert url.scheme == "" or href.startswith(index.as_uri() + "#"), href
        assert "Fig. 3" not in driver.page_source or "rsse_vs_q" in driver.page_source
        captions = driver.find_elements("css selector", "figcaption")
        assert len(captions) == len(want) and all(len(c.text) > len(c.text.split(" — ")[0]) + 3 for c in captions)
    finally:
        driver.quit()


def test_every_figure_and_table_records_what_made_it(results):
    import json

    from PIL import Image

    from rfstudy.core.params import load

    digest = load("ci").digest()
    png = next((results / "figures").glob("*.png"))
    assert digest in Image.open(png).text["Description"]
    pdf = png.with_suffix(".pdf").read_bytes()
    assert digest.encode() in pdf                                      # the PDF's Subject
    tables = [p for p in (results / "tables").glob("*.csv")]
    assert tables
    for t in tables:
        meta = json.loads(t.with_name(f"{t.stem}.meta.json").read_text())
        assert meta["params_digest"] == digest and meta["profile"] == "ci" and "commit" in meta
