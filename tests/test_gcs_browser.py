"""The ground control station's page in a real headless Chromium (Debian's ``chromium``, via Playwright).

``.ci/run`` installs the browser where it is missing, so CI runs this instead of skipping it.
"""

import math
import shutil

import numpy as np
import pytest

from fwflock.config import GcsConfig
from fwflock.gcs.live import LiveFlight
from fwflock.gcs.uvicorn_host import BackgroundServer, chromium_path

pytest.importorskip("playwright", reason="needs Playwright: pip install 'fwflock[gcs,dev]'")
pytestmark = pytest.mark.skipif(
    chromium_path() is None, reason="needs a Chromium; none found (apt-get install chromium)"
)


@pytest.fixture(scope="module")
def served():
    flight = LiveFlight("rule", GcsConfig(followers=4, time_factor=5.0), seed=2)
    with BackgroundServer(flight) as server:
        yield server, flight


def test_the_page_draws_the_squad_and_flies_the_leader(served, tmp_path):
    from PIL import Image
    from playwright.sync_api import sync_playwright

    server, flight = served
    assert shutil.which(chromium_path())
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), args=["--no-sandbox"])
        landing = browser.new_page()  # without the token: the landing page only (its 401 is expected)
        landing.goto(server.base)
        assert "open the URL printed in the terminal" in landing.content()
        landing.close()
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("console", lambda m: errors.append(m.text) if m.type in ("error", "warning") else None)
        page.goto(server.url)  # the printed URL: the token goes into a cookie, the page loads
        assert page.url == server.base
        page.wait_for_function("() => window.gcs && window.gcs.draws > 10 && window.gcs.last.followers.length === 4")

        shot = tmp_path / "gcs.png"
        page.locator("#map").screenshot(path=str(shot))
        img = np.asarray(Image.open(shot).convert("RGB")).astype(float)
        assert img.shape[0] > 300 and img.shape[1] > 500
        # The background is one dark colour; the UAV glyphs, trails and annulus are not.
        background = img[2, 2]
        drawn = (np.abs(img - background).sum(-1) > 60).mean()
        assert 0.002 < drawn < 0.5, drawn
        bright = (img.min(-1) > 200).sum()  # the white leader glyph and the scale bar
        assert bright > 30, bright

        page.locator("#map").click()  # focus the page, not a control
        page.keyboard.press("ArrowRight")
        page.wait_for_function("() => window.gcs.last.command[0] === 5")
        assert float(flight.command[0]) == pytest.approx(math.radians(5.0))
        page.keyboard.press("ArrowUp")
        page.wait_for_function("() => window.gcs.last.command[1] === 16")
        assert float(flight.command[1]) == pytest.approx(16.0)

        page.click("#join")
        page.wait_for_function("() => window.gcs.last.followers.length === 5")
        assert flight.n_followers == 5
        page.keyboard.press("k")
        page.wait_for_function("() => window.gcs.last.followers.length === 4")
        assert flight.n_followers == 4

        page.select_option("#time-factor", "10")
        page.wait_for_function("() => window.gcs.last.time_factor === 10")
        opts = page.eval_on_selector_all("#controller option", "os => os.map(o => o.value)")
        assert opts == list(server.station.controllers)

        other = browser.new_page()  # a second page watches; it cannot take the stick silently
        other.goto(server.url)
        other.wait_for_function("() => window.gcs && window.gcs.last && window.gcs.last.holder === 0")
        assert other.is_visible("#force") and not other.is_visible("#release")
        other.click("#force")
        page.wait_for_function("() => window.gcs.errors.some(e => e.includes('you no longer hold the stick'))")
        other.click("#release")
        page.wait_for_function("() => window.gcs.last.holder === null")
        page.click("#take")
        page.wait_for_function("() => window.gcs.last.holder === window.gcs.hello.client")
        other.close()
        assert errors == []  # no script error and no Content-Security-Policy violation
        browser.close()
