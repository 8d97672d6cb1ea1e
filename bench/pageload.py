"""Page-load bench of the trial page: how long until a first trial is playable, and how many bytes that takes,
in Chromium throttled to 3, 10 and 50 Mbit/s (CDP Network.emulateNetworkConditions), with a cold cache.

`python -m bench.pageload [--label after] [--app-root DIR] [--stimuli DIR] [--runs 3] [--out FILE.json]`

The app (of this checkout, or of `--app-root`, e.g. an older commit unpacked with `git archive`) is served by
gunicorn through its scripts/serve.sh on the given stimulus folder (default: demo/stimuli of `make demo`, else
the tests' fixture folder). Each run opens the researcher's preview of the first utterance, which renders the
participant's trial template and runs the same player on the same files, in a fresh browser context (empty
cache: a participant's first trial, before anything is cached), and waits until the trial is playable: the
play button enabled and not busy, `window.trialState.loaded` (the three motions parsed, the speech decoded,
the stage built). Reported per rate: seconds from navigation start to playable (median and all runs) and the
bytes received until then (Resource Timing's transferSize, headers included), by kind. The result is merged
under `--label` into bench/out/pageload.json, so a "before" and an "after" run sit side by side.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import platform
import secrets
import statistics
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

from playwright.sync_api import Browser, sync_playwright

from bench.report import write_report
from bench.server import REPO, Launch, start_server
from generator.render_page import CHROMIUM, CHROMIUM_ARGS  # headless, WebGL in software
from study.testing import write_stimulus_folder

OUT = REPO / "bench" / "out" / "pageload.json"
# Records the moment the page becomes playable, by the page's own clock (0 = navigation start).
PLAYABLE_JS = """
(() => {
  const check = () => {
    const play = document.getElementById('play');
    if (window.__playableMs !== undefined || play === null || play.disabled) return;
    if (play.getAttribute('aria-disabled') === 'true') return;
    if (!(window.trialState && window.trialState.loaded)) return;
    window.__playableMs = performance.now();
  };
  new MutationObserver(check).observe(document, {
    subtree: true, childList: true, attributes: true, attributeFilter: ['disabled', 'aria-disabled'],
  });
})();
"""
# Bytes over the network up to `until` ms, by kind (the page itself, scripts, styles, the trial's files).
BYTES_JS = """(until) => {
  const kinds = {page: 0, script: 0, style: 0, stimulus: 0, other: 0};
  const nav = performance.getEntriesByType('navigation')[0];
  kinds.page += nav.transferSize;
  for (const entry of performance.getEntriesByType('resource')) {
    if (entry.responseEnd > until) continue;
    const path = new URL(entry.name).pathname;
    const kind = path.endsWith('.js') ? 'script' : path.endsWith('.css') ? 'style'
      : path.includes('/media/') || path.startsWith('/m/') ? 'stimulus' : 'other';
    kinds[kind] += entry.transferSize;
  }
  return kinds;
}"""


@dataclass(frozen=True)
class PageloadConfig:
    """What one bench run measures: the rates, the link's round trip, runs per rate, the page's time limit."""

    rates_mbit: tuple[float, ...] = (3.0, 10.0, 50.0)
    latency_ms: float = 40.0  # round trip added to every request, a typical home connection
    upload_share: float = 0.25  # upload bandwidth as a share of download (asymmetric home links)
    runs: int = 3
    timeout_s: float = 120.0


def default_stimuli(workdir: Path) -> Path:
    """demo/stimuli of `make demo` (the generator's files, 51 joints at 60 fps) when present, else the tests'
    fixture folder written into `workdir` (10 joints at 30 fps: smaller files)."""
    demo = REPO / "demo" / "stimuli"
    if (demo / "manifest.json").is_file():
        return demo
    folder = workdir / "stimuli"
    write_stimulus_folder(folder)
    return folder


@contextmanager
def serve(app_root: Path, stimuli_dir: Path, workdir: Path) -> Iterator[tuple[str, str]]:
    """gunicorn serving `app_root`'s app (its scripts/serve.sh, its code first on the path, bench/server.py);
    yields (url, researcher password)."""
    password = secrets.token_urlsafe(16)
    launch = Launch(
        database_url=f"sqlite:///{workdir / 'study.db'}",
        stimuli_dir=stimuli_dir,
        workdir=workdir,
        secret_key=secrets.token_hex(32),
        # one browser loads one page: one process (its threads serve the page's parallel requests) is enough,
        # and needs no shared storage for the researcher login's throttle
        workers=1,
        threads=8,
        repo=app_root,
        extra_env=(("STUDY_RESEARCHER_PASSWORD", password),),
    )
    server = start_server(launch)
    try:
        yield server.url, password
    finally:
        server.stop()


def first_utterance(stimuli_dir: Path) -> str:
    return json.loads((stimuli_dir / "manifest.json").read_text())["utterances"][0]["utterance"]


def measure_once(
    browser: Browser, url: str, password: str, rate_mbit: float, config: PageloadConfig
) -> dict[str, object]:
    """One cold load of the trial page at `rate_mbit`: seconds to playable and bytes received until then."""
    # The credential on every request from the start, as a participant's cookie is: no 401 round trips.
    token = base64.b64encode(f"researcher:{password}".encode()).decode()
    context = browser.new_context(
        viewport={"width": 1280, "height": 800}, extra_http_headers={"Authorization": f"Basic {token}"}
    )
    try:
        context.add_init_script(PLAYABLE_JS)
        page = context.new_page()
        cdp = context.new_cdp_session(page)
        cdp.send("Network.enable")
        bytes_per_s = rate_mbit * 1e6 / 8
        cdp.send(
            "Network.emulateNetworkConditions",
            {
                "offline": False,
                "latency": config.latency_ms,
                "downloadThroughput": bytes_per_s,
                "uploadThroughput": bytes_per_s * config.upload_share,
            },
        )
        page.goto(url, wait_until="commit", timeout=config.timeout_s * 1000)
        page.wait_for_function("window.__playableMs !== undefined", timeout=config.timeout_s * 1000)
        playable_ms = page.evaluate("window.__playableMs")
        kinds = page.evaluate(BYTES_JS, playable_ms)
        three = page.evaluate(
            "performance.getEntriesByType('resource').map((e) => e.name).filter((n) => n.includes('/three'))"
        )
    finally:
        context.close()
    return {
        "playable_s": playable_ms / 1000,
        "bytes": sum(kinds.values()),
        "bytes_by_kind": kinds,
        "three": three,
    }


def run(app_root: Path, stimuli_dir: Path, config: PageloadConfig) -> dict[str, object]:
    """Every rate, `config.runs` times each, against one server of `app_root`."""
    results: dict[str, object] = {}
    with tempfile.TemporaryDirectory(prefix="pageload-") as tmp, sync_playwright() as playwright:
        with serve(app_root, stimuli_dir, Path(tmp)) as (base_url, password):
            url = f"{base_url}/researcher/preview/{first_utterance(stimuli_dir)}/0"
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
            try:
                for rate in config.rates_mbit:
                    runs = [measure_once(browser, url, password, rate, config) for _ in range(config.runs)]
                    seconds = [r["playable_s"] for r in runs]
                    results[f"{rate:g}"] = {
                        "playable_s_median": statistics.median(seconds),
                        "playable_s": seconds,
                        "bytes_median": statistics.median(r["bytes"] for r in runs),
                        "bytes_by_kind": runs[0]["bytes_by_kind"],
                        "three_urls": runs[0]["three"],
                    }
                    each = ", ".join(f"{s:.2f}" for s in seconds)
                    print(
                        f"{rate:>5g} Mbit/s: playable after {statistics.median(seconds):.2f} s (runs {each}),"
                        f" {results[f'{rate:g}']['bytes_median']:,.0f} bytes {runs[0]['bytes_by_kind']}",
                        flush=True,
                    )
            finally:
                browser.close()
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--label", default="after", help="key of this run in the JSON (e.g. before, after)")
    parser.add_argument("--app-root", type=Path, default=REPO, help="checkout whose app is served")
    parser.add_argument("--stimuli", type=Path, default=None, help="stimulus folder (default: see above)")
    parser.add_argument("--runs", type=int, default=PageloadConfig.runs, help="loads per rate")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    if not CHROMIUM.exists():
        print(f"{CHROMIUM} is absent: `make system-packages` installs Debian's chromium", file=sys.stderr)
        return 1
    app_root = args.app_root.resolve()
    if not (app_root / "scripts" / "serve.sh").is_file():
        print(f"--app-root {app_root}: no scripts/serve.sh there", file=sys.stderr)
        return 1
    config = PageloadConfig(runs=args.runs)
    with tempfile.TemporaryDirectory(prefix="pageload-stimuli-") as tmp:
        stimuli_dir = args.stimuli.resolve() if args.stimuli else default_stimuli(Path(tmp))
        if not (stimuli_dir / "manifest.json").is_file():
            print(f"--stimuli {stimuli_dir}: no manifest.json there", file=sys.stderr)
            return 1
        print(f"{args.label}: app {app_root}, stimuli {stimuli_dir}", flush=True)
        results = run(app_root, stimuli_dir, config)
    report = json.loads(args.out.read_text()) if args.out.is_file() else {}
    report[args.label] = {
        "app_root": str(app_root),
        "stimuli": str(stimuli_dir),
        "config": asdict(config),
        "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} CPUs",
        "rates_mbit": results,
    }
    write_report(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
