"""Drives the therapist's console in a real headless browser (Debian's chromium through its
chromedriver, Selenium's WebDriver client): the page loads, its plots update, beta is changed
and the task state echoes it, an invalid beta is refused with its reason, the emergency stop
is pressed and the joint stage's SafeHold appears. Saves a screenshot.

usage: console_browser.py URL SCREENSHOT.png
Exit 0 when every step held; otherwise prints the step that did not and exits 1.
"""
import shutil
import sys
import time

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By


def browser():
    opts = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1400,1000"):
        opts.add_argument(a)
    opts.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    driver = shutil.which("chromedriver") or "/usr/bin/chromedriver"
    return webdriver.Chrome(service=Service(executable_path=driver), options=opts)


def wait_for(what, check, seconds=10.0):
    end = time.monotonic() + seconds
    last = None
    while time.monotonic() < end:
        try:
            last = check()
            if last:
                return last
        except Exception as e:  # an element not there yet
            last = repr(e)
        time.sleep(0.1)
    raise AssertionError(f"{what}: not within {seconds} s (last seen: {last!r})")


def main(url, shot):
    d = browser()
    text = lambda i: d.find_element(By.ID, i).text
    try:
        d.get(url)
        wait_for("the stream is live", lambda: text("link") == "live")
        f0 = int(wait_for("a first frame", lambda: int(text("frames")) > 0 and text("frames")))
        wait_for("frames keep coming", lambda: int(text("frames")) >= f0 + 5)
        # The plots have data: the COG_z plot's canvas draws its lines and grid (the empty
        # plot's "no data yet" is a few hundred pixels).
        drawn = lambda: d.execute_script(
            "const c=document.querySelectorAll('canvas')[1];const g=c.getContext('2d');"
            "const p=g.getImageData(0,0,c.width,c.height).data;let n=0;"
            "for(let i=3;i<p.length;i+=4){if(p[i])n++;}return n;")
        wait_for("the COG_z plot drawn", lambda: drawn() > 2000 and drawn())
        wait_for("the joint tracks", lambda: text("mode") == "Track", 15)
        # beta needs a patient joint: the knee first, then beta 0.7, echoed by the task state.
        d.find_element(By.CSS_SELECTOR, ".pj[value=knee]").click()
        d.find_element(By.ID, "apply-roles").click()
        wait_for("the roles applied", lambda: "applied" in text("message"))
        beta = d.find_element(By.ID, "beta")
        beta.clear()
        beta.send_keys("0.7")
        d.find_element(By.ID, "apply-beta").click()
        wait_for("beta applied", lambda: "applied" in text("message"))
        wait_for("the task state echoes beta 0.70", lambda: text("beta-state") == "0.70")
        # An invalid beta: refused, with its reason, and nothing changed.
        beta.clear()
        beta.send_keys("1.5")
        d.find_element(By.ID, "apply-beta").click()
        wait_for("beta 1.5 refused", lambda: "must be in [0, 1]" in text("message"))
        assert "refused" in d.find_element(By.ID, "message").get_attribute("class")
        assert text("beta-state") == "0.70", text("beta-state")
        # The emergency stop: the joint stage's SafeHold, and the stop's badge, on the page.
        d.find_element(By.ID, "estop").click()
        wait_for("SafeHold on the page", lambda: text("mode") == "SafeHold", 5)
        wait_for("the stop's badge", lambda: d.find_element(By.ID, "stopped").is_displayed(), 5)
        time.sleep(0.5)
        d.save_screenshot(shot)
        print(f"console_browser: every step held; screenshot {shot}")
    finally:
        d.quit()


if __name__ == "__main__":
    try:
        main(sys.argv[1], sys.argv[2])
    except AssertionError as e:
        print(f"console_browser: {e}")
        sys.exit(1)
