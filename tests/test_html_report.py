"""The report as a web page (hw4lib.webpage), checked in a real browser: Debian's headless Chromium driven by
selenium through chromium-driver, with no network and nothing downloaded at run time.

The page is built from the notebooks that the session fixture ``executed_notebooks`` executed once (the
smoke budget), and opened twice: from disk (file://) and from a static server on 127.0.0.1. Each time the
checker asks: did any request leave the page's own files, or find nothing; did the console log an error; does
every ``<video>`` load its metadata and play; has every image a natural width; is any ``$...$`` left untypeset;
are the section headings those of the PDF. Another test breaks a copy of the page (one mp4 deleted, one
script from a CDN) and asserts the checker says so. Chromium runs with every host name resolving to nothing
and a dead proxy on loopback, so even a page that asks for the network sends nothing off the machine.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import http.server
import json
import os
import re
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from hw4lib.report import BUILD_LOG_TAG, StudentSettings, build_report, combine
from hw4lib.webpage import missing_mathjax, write_webpage
from tests import helpers

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--autoplay-policy=no-user-gesture-required", "--window-size=1280,900",
                  # nothing leaves the machine whatever the page asks: no name resolves, and any other
                  # address goes to a proxy on loopback where nothing listens (loopback itself is never proxied)
                  "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1", "--proxy-server=127.0.0.1:9")
CDN_SCRIPT = "https://cdn.jsdelivr.net/npm/mathjax@2.7.9/MathJax.js"
# Debian's fonts-mathjax (a dependency of libjs-mathjax) installs MathJax's fonts system-wide, and MathJax
# prefers installed fonts to its web fonts; a reader's machine has none, so the browser is shown none, and
# the page must load the web fonts it carries
FONTS_CONF = """<?xml version="1.0"?>
<!DOCTYPE fontconfig SYSTEM "fonts.dtd">
<fontconfig>
  <include ignore_missing="yes">/etc/fonts/fonts.conf</include>
  <selectfont><rejectfont><glob>*/mathjax/*</glob></rejectfont></selectfont>
</fontconfig>
"""
# Chromium's own pages (its new-tab page loads from these as it starts); no web page can request them
BROWSER_OWN = ("chrome://", "chrome-untrusted://", "devtools://")


def unavailable(reason: str) -> None:
    helpers.unavailable(reason, "chromium, chromium-driver and libjs-mathjax with `make system-deps`")


def browser_missing() -> str | None:
    missing = [f"{path} (Debian package {pkg})" for path, pkg in ((CHROMIUM, "chromium"),
                                                                 (CHROMEDRIVER, "chromium-driver"))
               if not path.exists()]
    if missing:
        return f"no headless Chromium here: missing {', '.join(missing)}; sudo make system-deps"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (requirements.txt; make venv)"
    return missing_mathjax()


# ---- the checker ------------------------------------------------------------------
@dataclass
class PageCheck:
    problems: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    headings: list[str] = field(default_factory=list)
    videos: list[dict] = field(default_factory=list)
    images: int = 0
    seconds: float = 0.0


# run in the page: wait for MathJax's first typeset, then play every video, then read the page
IN_PAGE = r"""
const done = arguments[arguments.length - 1];
const wait = ms => new Promise(resolve => setTimeout(resolve, ms));
(async () => {
  const out = {problems: [], headings: [], videos: [], images: 0};
  const start = Date.now();
  while (!(window.MathJax && MathJax.Hub && MathJax.Hub.Register) && Date.now() - start < 120000) await wait(50);  // limits: hang guards
  if (!(window.MathJax && MathJax.Hub)) out.problems.push("MathJax did not load");
  else await Promise.race([  // the hook returns nothing: a callback returned there is waited for (a deadlock)
                           new Promise(r => MathJax.Hub.Register.StartupHook("End", () => { MathJax.Hub.Queue(r); })),
                           wait(300000).then(() => out.problems.push("MathJax hung: not done typesetting in 300 s"))]);
  for (const v of document.querySelectorAll("video")) {
    const src = v.currentSrc || (v.querySelector("source") || v).getAttribute("src") || "";
    const info = {src: src};
    if (v.readyState < 1 && v.networkState !== 3 && !v.error) {  // 3: NETWORK_NO_SOURCE, it failed already
      await Promise.race([new Promise(r => { v.addEventListener("loadedmetadata", r, {once: true});
                                            v.addEventListener("error", r, {once: true});
                                            for (const s of v.querySelectorAll("source"))
                                              s.addEventListener("error", r, {once: true}); }),
                          wait(120000)]);
    }
    Object.assign(info, {readyState: v.readyState, duration: v.duration, width: v.videoWidth,
                         networkState: v.networkState, error: v.error && v.error.code});
    if (v.readyState < 1 || !(v.duration > 0) || !(v.videoWidth > 0)) {
      out.problems.push(`video ${src}: no metadata (readyState ${v.readyState}, networkState ${v.networkState}, ` +
                        `error ${v.error && v.error.code})`);
      out.videos.push(info);
      continue;
    }
    v.muted = true;
    const t0 = v.currentTime, frames0 = v.getVideoPlaybackQuality().totalVideoFrames;
    // the videos loop, and a smoke run's is two frames long: a reading of currentTime may always land back
    // at 0, so a loop (the seek back to the start, which only the end of the video starts) counts as having
    // played to the end; and some frame must have been decoded
    let furthest = t0, loops = 0;
    const seen = () => { furthest = Math.max(furthest, v.currentTime); };
    const looped = () => { if (!v.paused) loops += 1; };
    v.addEventListener("timeupdate", seen);
    v.addEventListener("seeking", looped);
    try { await v.play(); } catch (e) { out.problems.push(`video ${src}: play() failed: ${e}`); }
    const until = Date.now() + 120000;
    const played = () => (loops ? v.duration : furthest) - t0;
    const decoded = () => v.getVideoPlaybackQuality().totalVideoFrames - frames0;
    while (!(played() > 0 && decoded() > 0) && Date.now() < until) { seen(); await wait(20); }
    v.removeEventListener("timeupdate", seen);
    v.removeEventListener("seeking", looped);
    v.pause();
    Object.assign(info, {advanced: played(), loops: loops, frames: decoded()});
    if (!(info.advanced > 0)) out.problems.push(`video ${src}: currentTime did not advance after play()`);
    if (!(info.frames > 0)) out.problems.push(`video ${src}: no frame decoded after play()`);
    out.videos.push(info);
  }
  for (const img of document.images) {
    out.images += 1;
    if (!img.complete || !(img.naturalWidth > 0))
      out.problems.push(`image ${img.getAttribute("src").slice(0, 60)}: natural width ${img.naturalWidth}`);
  }
  const text = document.body.innerText;
  for (const m of text.matchAll(/\$[^$\n]{1,200}\$|\\\(|\\\[|\\begin\{/g))
    out.problems.push(`raw math left in the text: ${JSON.stringify(text.slice(m.index, m.index + 60))}`);
  const errors = document.querySelectorAll(".noError, .mjx-merror, .MathJax_Error, .MathJax_CHTML_Error");
  if (errors.length) out.problems.push(`${errors.length} math error(s): ${errors[0].textContent.slice(0, 60)}`);
  // the headings as their source reads: each typeset formula back to its TeX between dollars
  for (const h of document.querySelectorAll("main h1, main h2, main h3, main h4, main h5, main h6")) {
    const c = h.cloneNode(true);
    c.querySelectorAll(".anchor-link, .MathJax_Preview, .MathJax_CHTML, .mjx-chtml, .MJX_Assistive_MathML")
      .forEach(e => e.remove());
    c.querySelectorAll('script[type^="math/tex"]').forEach(s => {
      const d = s.type.includes("mode=display") ? "$$" : "$";
      s.replaceWith(document.createTextNode(d + s.textContent + d)); });
    out.headings.push(c.textContent.replace(/\s+/g, " ").trim());
  }
  done(out);
})().catch(e => done({problems: [`the checker failed in the page: ${e}`], headings: [], videos: [], images: 0}));
"""


@contextlib.contextmanager
def chromium():
    """Headless Chromium as root, a fresh profile, with its performance (network) and console logs."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="hw4-chromium-")
    fonts = Path(profile) / "fonts.conf"  # this machine's fonts less MathJax's (as on a reader's machine)
    fonts.write_text(FONTS_CONF)
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={profile}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    service = Service(executable_path=str(CHROMEDRIVER), env={**os.environ, "FONTCONFIG_FILE": str(fonts)})
    driver = webdriver.Chrome(options=options, service=service)
    try:
        driver.set_script_timeout(900)  # hang guards only: a working page needs seconds
        driver.set_page_load_timeout(300)
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def check_page(driver, url: str, own: str) -> PageCheck:
    """Open ``url`` and report every problem; ``own``: the URL prefix of the page's own files."""
    started = time.perf_counter()
    driver.get("about:blank")
    driver.get_log("performance"), driver.get_log("browser")  # what an earlier page left
    driver.get(url)
    found = driver.execute_async_script(IN_PAGE)
    check = PageCheck(problems=list(found["problems"]), headings=found["headings"], videos=found["videos"],
                      images=found["images"])
    urls: dict[str, str] = {}
    for entry in driver.get_log("performance"):
        message = json.loads(entry["message"])["message"]
        method, params = message["method"], message.get("params", {})
        if method == "Network.requestWillBeSent":
            request_url = params["request"]["url"]
            if request_url.startswith(BROWSER_OWN):
                continue
            urls[params["requestId"]] = request_url
            check.requests.append(request_url)
            if not request_url.startswith((own, "data:", "blob:")):
                check.problems.append(f"a request leaves the page's files: {request_url}")
        elif method == "Network.responseReceived" and params["response"].get("status", 200) >= 400:
            check.problems.append(f"{params['response']['url']}: HTTP {params['response']['status']}")
        elif method == "Network.loadingFailed" and not params.get("canceled"):
            check.problems.append(f"{urls.get(params['requestId'], '?')}: failed ({params.get('errorText')})")
    for entry in driver.get_log("browser"):
        if entry["level"] == "SEVERE":
            check.problems.append(f"console error: {entry['message'][:300]}")
    check.seconds = time.perf_counter() - started
    return check


@contextlib.contextmanager
def static_server(folder: Path):
    """``python -m http.server`` in a thread, on 127.0.0.1 only; yields its base URL."""
    handler = functools.partial(Quiet, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()


class Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:  # the checker reads the browser's log, not the server's
        pass


def pdf_headings(nb) -> list[str]:
    """The headings of the PDF, from the combined notebook: every markdown heading of the cells it keeps
    (all but ``remove-cell``; no ``build-log`` output), inline markup stripped, math left as its TeX."""
    headings = []
    for cell in nb.cells:
        tags = set(cell.get("metadata", {}).get("tags", []))
        if "remove-cell" in tags:
            continue
        if cell.cell_type == "markdown":
            sources = [cell.source]
        elif cell.cell_type == "code" and BUILD_LOG_TAG not in tags:
            sources = [o["data"]["text/markdown"] for o in cell.get("outputs", [])
                       if "text/markdown" in o.get("data", {})]
        else:
            sources = []
        for source in sources:
            source = re.sub(r"```.*?```", "", source, flags=re.S)
            for line in source.splitlines():
                m = re.match(r"\s{0,3}#{1,6}\s+(.*?)\s*#*\s*$", line)
                if m:
                    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", m.group(1))
                    headings.append(re.sub(r"\*\*|__|`", "", text).strip())
    return headings


# ---- the page, built once from the session's executed notebooks -------------------
@pytest.fixture(scope="module")
def web_page(request, tmp_path_factory):
    why = browser_missing()
    if why:
        unavailable(why)
    _, notebooks = request.getfixturevalue("executed_notebooks")  # executed only if a browser can check them
    combined = combine({name: nb for name, (nb, _) in notebooks.items()}, StudentSettings())
    out = tmp_path_factory.mktemp("web") / "hw4_report.html"
    page = write_webpage(combined, out)
    return page, combined


@pytest.fixture(scope="module")
def browser(web_page):
    with chromium() as driver:
        yield driver


def assert_clean(check: PageCheck, page, combined) -> None:
    assert not check.problems, "\n".join(check.problems)
    assert check.requests, "the performance log recorded no request"
    assert len(check.videos) == len(page.videos) >= 2, check.videos  # DDPG's and TD3's
    assert all(v["advanced"] > 0 for v in check.videos), check.videos
    assert check.images >= 8, check.images
    assert check.headings == pdf_headings(combined), (check.headings, pdf_headings(combined))


def test_page_from_disk_plays_videos_typesets_math_and_stays_offline(web_page, browser):
    page, combined = web_page
    own = page.html.parent.as_uri() + "/"
    check = check_page(browser, page.html.as_uri(), own)
    assert_clean(check, page, combined)
    # every video and MathJax's files come from the folder beside the page, by relative paths
    assert {v["src"] for v in check.videos} == {p.as_uri() for p in page.videos}
    assert any("/hw4_report_files/mathjax/" in u for u in check.requests)
    # what a person sees: the first screen, and the TD3 video scrolled into view, paused on a frame (beside the page)
    browser.execute_script("window.scrollTo(0, 0)")
    browser.save_screenshot(str(page.html.parent / "hw4_report_first_screen.png"))
    browser.execute_async_script("""const done = arguments[arguments.length - 1];
        const v = [...document.querySelectorAll('video')].find(v => /td3-/.test(v.currentSrc));
        v.scrollIntoView({block: 'center'});
        v.addEventListener('seeked', () => setTimeout(done, 200), {once: true});
        v.currentTime = v.duration / 2;""")
    browser.save_screenshot(str(page.html.parent / "hw4_report_td3_video.png"))


def test_page_from_a_static_server(web_page, browser):
    page, combined = web_page
    with static_server(page.html.parent) as base:
        check = check_page(browser, base + page.html.name, base)
    assert_clean(check, page, combined)


def test_checker_reports_a_missing_video_and_a_script_from_the_network(web_page, browser, tmp_path):
    page, _ = web_page
    broken = tmp_path / "hw4_report.html"
    shutil.copytree(page.files, tmp_path / page.files.name)
    gone = tmp_path / page.files.name / "videos" / page.videos[-1].name
    gone.unlink()
    html = page.html.read_text()
    broken.write_text(html.replace("</head>", f'<script src="{CDN_SCRIPT}"></script>\n</head>', 1))
    check = check_page(browser, broken.as_uri(), tmp_path.as_uri() + "/")
    text = "\n".join(check.problems)
    assert f"a request leaves the page's files: {CDN_SCRIPT}" in text, text
    assert f"video {gone.as_uri()}: no metadata" in text, text
    assert re.search(rf"{re.escape(gone.as_uri())}: failed \(net::ERR_FILE_NOT_FOUND\)", text), text
    assert "console error" in text, text
    # the rest of the page is still fine: the checker names what is broken, nothing else
    assert not [p for p in check.problems if gone.name not in p and CDN_SCRIPT not in p], text


def test_build_report_writes_the_page_beside_the_pdf(executed_notebooks, tmp_path, monkeypatch):
    """``build_report`` writes the page from the same combined notebook as the PDF (typesetting stubbed)."""
    if missing_mathjax():
        unavailable(missing_mathjax())
    import hw4lib.report as report

    out_dir, _ = executed_notebooks
    build = tmp_path / "build"
    shutil.copytree(out_dir / "executed", build / "executed")
    monkeypatch.setattr(report, "require_tex_tools", lambda: None)
    fake = {"missing_characters": [], "overfull_boxes": 0, "widest_overfull_pt": 0.0}
    monkeypatch.setattr(report, "typeset", lambda tex, resources, pdf: copy.deepcopy(fake))
    result = build_report(build, tmp_path / "no-report.toml", execute=False, progress=False)
    assert result.html == build / "hw4_report.html" and result.html.exists()
    videos = sorted(p.name for p in (build / "hw4_report_files" / "videos").iterdir())
    assert [re.sub(r"-seed\d+\.mp4$", "", name) for name in videos] == ["ddpg", "td3"], videos
    log = (build / "hw4_report.log").read_text()
    assert "hw4_report.html: 2 video(s) in hw4_report_files/videos" in log, log
    page = result.html.read_text()
    assert "data:video/mp4" not in page and f'src="hw4_report_files/videos/{videos[1]}"' in page
    assert not re.search(r"""\bsrc=["']?(https?:)?//|<link[^>]*href=["']?(https?:)?//""", page), "loads from outside"
