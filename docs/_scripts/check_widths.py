"""Check that every page of the built docs fits a 1280 x 800 browser window: run before a release.

Opens each HTML page of the build in headless Chromium (Debian's ``chromium`` package), offline,
at 1280 x 800, waits for MathJax to typeset, and reports every element of the page's text column
that is wider than the column: a table, a code block or an equation that scrolls, is clipped, or
runs off the page. It exits 1 if it found any. From the repository root::

    python docs/_scripts/check_widths.py                   # builds the docs into a temporary folder
    python docs/_scripts/check_widths.py --html /tmp/docs  # checks a build made with sphinx-build

It drives the browser through the Chrome DevTools protocol over a pipe
(``--remote-debugging-pipe``: JSON messages on file descriptors 3 and 4), so it needs nothing but
the standard library and the browser. The test suite does not run it: it would need a browser.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
WIDTH, HEIGHT = 1280, 800
# Offline, with nothing of the user's profile: a fresh profile folder, no updates, no sync.
BROWSER_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
    "--remote-debugging-pipe",
    f"--window-size={WIDTH},{HEIGHT}",
)
# Generated pages that are not the documentation's text: the source listings, the index, search.
SKIPPED = ("search.html", "genindex.html", "py-modindex.html")
PAGE_SECONDS = 30

# Runs in the page: every element of the text column whose content is wider than the column
# (so that it scrolls or is cut off), or that reaches past the column's right edge.
MEASURE = r"""
(() => {
  const column = document.querySelector('[itemprop="articleBody"]') || document.body;
  const box = column.getBoundingClientRect();
  const right = box.left + column.clientWidth;
  const found = [];
  const describe = (element) => {
    const name = element.tagName.toLowerCase();
    const classes = typeof element.className === 'string' ? element.className.trim() : '';
    const css = classes ? '.' + classes.split(/\s+/).join('.') : '';
    const section = element.closest('section[id]');
    const text = (element.textContent || '').replace(/\s+/g, ' ').trim().slice(0, 70);
    return {element: name + css, section: section ? section.id : '', text: text};
  };
  for (const element of column.querySelectorAll('*')) {
    // A finding's children are the same finding; MathJax's copy for screen readers is clipped on purpose.
    if (element.closest('.found-overflow, mjx-assistive-mml')) continue;
    const rect = element.getBoundingClientRect();
    if (rect.width === 0 && rect.height === 0) continue;
    const scrolls = element.scrollWidth > element.clientWidth + 1 && element.clientWidth > 0
      && getComputedStyle(element).overflowX !== 'visible';
    const past = rect.right > right + 1;
    if (!scrolls && !past) continue;
    const width = Math.round(Math.max(element.scrollWidth, rect.width, rect.right - box.left));
    found.push({...describe(element), width: width, column: Math.round(column.clientWidth), past: past});
    element.classList.add('found-overflow');
  }
  return found;
})()
"""
MATH_READY = "window.MathJax && MathJax.startup ? MathJax.startup.promise.then(() => true) : true"


def _as_fds_3_and_4(commands: int, answers: int) -> None:
    """In the browser's process before it starts: its ends of the pipes as fds 3 and 4."""
    # Copied above 10 first, so that moving one onto 3 or 4 cannot overwrite the other.
    high = fcntl.fcntl(commands, fcntl.F_DUPFD, 10), fcntl.fcntl(answers, fcntl.F_DUPFD, 10)
    os.dup2(high[0], 3)
    os.dup2(high[1], 4)


class Browser:
    """A headless Chromium page, driven by DevTools protocol messages over a pipe.

    :param executable: the browser's program
    :param profile: an empty folder for the browser's profile
    """

    def __init__(self, executable: str, profile: pathlib.Path) -> None:
        ours_in, theirs_out = os.pipe()  # the browser writes its answers to its fd 4
        theirs_in, ours_out = os.pipe()  # and reads our commands from its fd 3
        self.process = subprocess.Popen(
            [executable, *BROWSER_FLAGS, f"--user-data-dir={profile}", "about:blank"],
            preexec_fn=lambda: _as_fds_3_and_4(theirs_in, theirs_out),
            close_fds=False,  # the pipes' other ends are close-on-exec; fds 3 and 4 are not
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(theirs_in)
        os.close(theirs_out)
        self.reader = os.fdopen(ours_in, "rb", buffering=0)
        self.writer = os.fdopen(ours_out, "wb", buffering=0)
        self.pending = b""
        self.next_id = 0
        self.events: list[dict[str, Any]] = []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.call("Page.enable", session=True)
        metrics = {"width": WIDTH, "height": HEIGHT, "deviceScaleFactor": 1, "mobile": False}
        self.call("Emulation.setDeviceMetricsOverride", session=True, **metrics)

    def _message(self) -> dict[str, Any]:
        while b"\0" not in self.pending:
            chunk = self.reader.read(1 << 16)
            if not chunk:
                raise RuntimeError("the browser closed its pipe (did it start? try running it by hand)")
            self.pending += chunk
        message, self.pending = self.pending.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, session: bool = False, **params: Any) -> dict[str, Any]:
        """Send one command and return its result; events that arrive meanwhile are kept."""
        self.next_id += 1
        command: dict[str, Any] = {"id": self.next_id, "method": method, "params": params}
        if session:
            command["sessionId"] = self.session
        self.writer.write(json.dumps(command).encode() + b"\0")
        while True:
            message = self._message()
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]
            self.events.append(message)

    def wait_for(self, event: str, deadline: float) -> None:
        """Wait for a page event (``Page.loadEventFired``)."""
        while not any(message.get("method") == event for message in self.events):
            if time.monotonic() > deadline:
                raise TimeoutError(event)
            self.events.append(self._message())
        self.events.clear()

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (a promise's, once it settles)."""
        result = self.call(
            "Runtime.evaluate", session=True, expression=expression, awaitPromise=True, returnByValue=True
        )
        if "exceptionDetails" in result:
            raise RuntimeError(f"in the page: {result['exceptionDetails']}")
        return result["result"].get("value")

    def measure(self, page: pathlib.Path) -> list[dict[str, Any]]:
        """Open a page and return what is wider than its column."""
        self.events.clear()
        self.call("Page.navigate", session=True, url=page.resolve().as_uri())
        self.wait_for("Page.loadEventFired", time.monotonic() + PAGE_SECONDS)
        self.evaluate(MATH_READY)
        return self.evaluate(MEASURE)

    def close(self) -> None:
        with contextlib.suppress(RuntimeError, OSError):  # it may be gone already
            self.call("Browser.close")
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def build(out: pathlib.Path) -> None:
    """Build the docs as CI does (every warning an error) into ``out``."""
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html"]
    subprocess.run([*command, str(ROOT / "docs"), str(out)], check=True)


def pages(html: pathlib.Path) -> list[pathlib.Path]:
    """The documentation's pages of a build: not the source listings, the index or the search."""
    found = [
        path
        for path in sorted(html.rglob("*.html"))
        if path.name not in SKIPPED and not {"_static", "_modules", "_sources"} & set(path.parts)
    ]
    if not found:
        raise SystemExit(f"no HTML pages in {html}: is it a sphinx-build output folder?")
    return found


def check(html: pathlib.Path, executable: str) -> dict[str, list[dict[str, Any]]]:
    """Every page's elements wider than its column, by page (pages that fit are left out)."""
    findings: dict[str, list[dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory(prefix="check_widths_profile_") as profile:
        browser = Browser(executable, pathlib.Path(profile))
        try:
            for page in pages(html):
                wide = browser.measure(page)
                if wide:
                    findings[page.relative_to(html).as_posix()] = wide
        finally:
            browser.close()
    return findings


def report(findings: dict[str, list[dict[str, Any]]], checked: int) -> str:
    lines = []
    for page, wide in findings.items():
        for item in wide:
            where = "runs off the column" if item["past"] else "scrolls or is clipped"
            lines.append(
                f"{page}#{item['section']}: {item['element']} {item['width']} px in a {item['column']} px "
                f"column ({where}): {item['text']!r}"
            )
    count = sum(len(wide) for wide in findings.values())
    lines.append(f"{checked} pages checked at {WIDTH}x{HEIGHT}: {count} elements wider than their column")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--html", type=pathlib.Path, help="a built HTML folder (default: build one now)")
    parser.add_argument("--browser", default="chromium", help="the browser's program (default: chromium)")
    args = parser.parse_args(argv)
    executable = shutil.which(args.browser)
    if executable is None:
        parser.error(f"--browser: {args.browser!r} is not installed (on Debian: apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="check_widths_html_") as temporary:
        html = args.html
        if html is None:
            html = pathlib.Path(temporary)
            build(html)
        elif not html.is_dir():
            parser.error(f"--html: {html} is not a folder")
        findings = check(html, executable)
        print(report(findings, len(pages(html))))
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
