"""The trial player in headless Chromium for the render command (generator/render.py): the checkout's render
page (templates/render.html, static/js/render.js and the player's modules, three.js from node_modules) served
by request interception, and the frames it draws at the times it is given, as PNG bytes.

The same ES modules the participants' trial page runs draw every frame; only the clock differs (none: each
frame's time is set explicitly). WebGL runs on ANGLE's software rasteriser, so no GPU is needed.
"""

from __future__ import annotations

import base64
import mimetypes
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import sync_playwright

from generator.errors import InputError

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
PAGE = REPO / "templates" / "render.html"
STATIC = REPO / "static"
THREE_DIR = REPO / "node_modules" / "three"
ORIGIN = "http://render.gesturelab.invalid"
# Headless Chromium without a GPU: WebGL through ANGLE's SwiftShader; the rest keeps it off the network.
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)
LOAD_TIMEOUT_MS = 120_000
FIGURES = ("humanoid", "sticks")  # static/js/player/stage.js FIGURES


class RenderError(InputError):
    """A render that cannot be made: no chromium or player files, motions the player refuses, bad options."""


@dataclass(frozen=True)
class ShownMotion:
    """What the player made of one motion file: frames, frame rate and duration ((n_frames - 1) / fps)."""

    n_frames: int
    fps: float
    duration_s: float


def check_player_files() -> None:
    """Refuse early, naming what is missing, when this is not a checkout the player can run from."""
    if not CHROMIUM.exists():
        raise RenderError(f"{CHROMIUM} is absent: `make system-packages` installs Debian's chromium")
    if not (THREE_DIR / "build" / "three.module.js").is_file():
        raise RenderError(f"{THREE_DIR} is absent: `npm ci` (or `make node-env`) installs three.js")
    for path in (PAGE, STATIC / "js" / "render.js", STATIC / "js" / "player" / "stage.js"):
        if not path.is_file():
            raise RenderError(f"{path} is absent: the render command runs from a gesturelab checkout")


def _file_for(path: str, files: dict[str, Path]) -> Path | None:
    if path == "/":
        return PAGE
    if path in files:
        return files[path]
    for prefix, root in (("/static/", STATIC), ("/vendor/three/", THREE_DIR)):
        if path.startswith(prefix):
            file = (root / path.removeprefix(prefix)).resolve()
            return file if file.is_relative_to(root.resolve()) and file.is_file() else None
    return None


class PlayerPage:
    """One loaded render page: `frames(times)` draws the stage at each time and returns the PNGs."""

    def __init__(self, page) -> None:
        self._page = page

    def frames(self, times_s: Sequence[float]) -> list[bytes]:
        encoded = self._page.evaluate("(times) => window.renderPage.frames(times)", list(times_s))
        return [base64.b64decode(frame) for frame in encoded]


class PlayerBrowser:
    """Headless Chromium with the render page; `open(...)` loads motions into a fresh page."""

    def __init__(self, browser) -> None:
        self._browser = browser

    @contextmanager
    def open(
        self, motion_paths: Sequence[Path], *, width_px: int, height_px: int, figure: str
    ) -> Iterator[tuple[PlayerPage, list[ShownMotion]]]:
        """A page showing `motion_paths` side by side on a width x height canvas, drawn as `figure`."""
        files = {f"/motion/{k}.bvh": Path(p) for k, p in enumerate(motion_paths)}
        context = self._browser.new_context(
            viewport={"width": width_px, "height": height_px}, device_scale_factor=1
        )
        try:
            page = context.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda error: errors.append(str(error)))

            def serve(route) -> None:
                file = _file_for(urlparse(route.request.url).path, files)
                if file is None:
                    route.fulfill(status=404, body="not found")
                    return
                kind = "text/javascript" if file.suffix == ".js" else mimetypes.guess_type(file.name)[0]
                route.fulfill(status=200, content_type=kind or "text/plain", body=file.read_bytes())

            page.route(f"{ORIGIN}/**", serve)
            page.goto(f"{ORIGIN}/")
            try:
                page.wait_for_function("window.renderPage !== undefined", timeout=LOAD_TIMEOUT_MS)
            except PlaywrightError as exc:
                raise RenderError(f"the render page did not start: {'; '.join(errors) or exc}") from exc
            motions = [{"url": url, "source": str(path)} for url, path in files.items()]
            try:
                shown = page.evaluate(
                    "(args) => window.renderPage.load(args)",
                    {"motions": motions, "width": width_px, "height": height_px, "figure": figure},
                )
            except PlaywrightError as exc:
                # The player's own message (a MotionError names the file, line and numbers) without the stack.
                message = str(exc).split("\n")[0].removeprefix("Error: ").removeprefix("page.evaluate: ")
                raise RenderError(f"the player refused the motions: {message}") from exc
            yield (
                PlayerPage(page),
                [ShownMotion(int(s["nFrames"]), float(s["fps"]), float(s["durationS"])) for s in shown],
            )
        finally:
            context.close()


@contextmanager
def player_browser() -> Iterator[PlayerBrowser]:
    """Start headless Chromium for rendering (checks the player's files first)."""
    check_player_files()
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
        try:
            yield PlayerBrowser(browser)
        finally:
            browser.close()
