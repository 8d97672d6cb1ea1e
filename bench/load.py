"""Load test of the study app: simulated participants over loopback against gunicorn (scripts/serve.sh,
several workers) on SQLite (WAL) and PostgreSQL; latency per route, then a check from the database that
nothing was lost.

`python -m bench.load [--participants 200] [--db sqlite,postgres] [--think-scale 1] [--out FILE.json]`

Each participant is a thread with its own cookie jar that walks the whole flow as a browser would (entry with
PROLIFIC_PID, consent, the sound check's spoken number recognised in its WAV, 15 trials and the in-trial
checks with their media, each clip played for its real length before the answers, the page check, the end
page's completion code) with think times, retries with backoff on connection errors and 5xx, duplicate and
double-clicked submissions, reloads, a second tab, and abandoned sessions. The run is bounded by
--participants and --max-duration-s. Exit status 0 when the database verification passes and the latency
target is met, 1 when the verification fails, 2 when only the latency target is missed.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import secrets
import sys
import tempfile
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np

from bench.load_check import latency_table, server_errors, server_samples, verify
from bench.load_config import LoadConfig
from bench.load_hearing import Hearing
from bench.load_participant import Outcome, Recorder, SimParticipant
from bench.report import machine, machine_line, write_report
from bench.server import Launch, add_server_arguments, database, start_server
from study.db import make_engine
from study.definition import DEFAULT_DEFINITION, StudyDefinition, load_definition
from study.testing import write_stimulus_folder

REPO = Path(__file__).resolve().parents[1]
SUBMIT_ROUTE = "POST /p/trial/<i>"


# ---------------------------------------------------------------- one run per database


def run_participants(
    base_url: str, config: LoadConfig, definition: StudyDefinition, hearing: Hearing
) -> tuple[list[Outcome], Recorder, float]:
    recorder = Recorder()
    t0 = time.monotonic()
    deadline = t0 + config.max_duration_s
    rng = np.random.default_rng(config.seed)
    delays = rng.uniform(0, config.ramp_s, size=config.participants)
    sims = [
        SimParticipant(i, base_url, config, definition, hearing, recorder, deadline)
        for i in range(config.participants)
    ]
    with concurrent.futures.ThreadPoolExecutor(
        max_workers=config.participants, thread_name_prefix="participant"
    ) as pool:
        outcomes = list(pool.map(lambda pair: pair[0].run(pair[1]), zip(sims, delays, strict=True)))
    return outcomes, recorder, time.monotonic() - t0


def run_database(kind: str, config: LoadConfig, stimuli_dir: Path, workdir: Path) -> dict:
    """Serve, load, stop, verify: the result for one database."""
    definition, _ = load_definition(DEFAULT_DEFINITION)
    hearing = Hearing.of_folder(stimuli_dir, definition)
    with database(kind, workdir, pg_admin_url=config.pg_admin_url) as url:
        server = start_server(
            Launch(
                database_url=url,
                stimuli_dir=stimuli_dir,
                workdir=workdir,
                secret_key=secrets.token_hex(32),
                workers=config.workers,
                threads=config.threads,
                extra_env=(("STUDY_COMPLETION_CODE", config.completion_code),),
            )
        )
        try:
            outcomes, recorder, wall_s = run_participants(server.url, config, definition, hearing)
        finally:
            server.stop()
        engine = make_engine(url)
        try:
            verification = verify(engine, outcomes, definition)
        finally:
            engine.dispose()
        states = Counter(o.state for o in outcomes)
        client = latency_table(recorder.samples)
        n_requests = len(recorder.samples)
        submit = client.get(SUBMIT_ROUTE, {})
        return {
            "database": kind,
            "wall_s": round(wall_s, 1),
            "requests": n_requests,
            "throughput_rps": round(n_requests / wall_s, 1),
            "submissions_per_s": round(submit.get("n", 0) / wall_s, 2),
            "participants": dict(states),
            "failures": [o.detail for o in outcomes if o.state == "failed"][:10],
            "behaviour": {
                k: sum(getattr(o, k) for o in outcomes)
                for k in ("retries", "duplicates", "double_clicks", "reloads", "second_tabs")
            },
            "client_latency": client,
            "server_latency": latency_table(server_samples(server.access_log)),
            "server_errors": server_errors(server.log_path),
            "submit_p99_ms": submit.get("p99_ms"),
            "submit_p99_target_met": submit.get("p99_ms", np.inf) < config.submit_p99_target_ms,
            "verification": verification,
        }


def print_result(result: dict) -> None:
    print(f"\n== {result['database']}: {result['participants']}  {result['wall_s']} s, "
          f"{result['requests']} requests, {result['throughput_rps']} req/s, "
          f"{result['submissions_per_s']} submissions/s")  # fmt: skip
    print(f"   behaviour: {result['behaviour']}")
    header = " ".join(f"{h:>8s}" for h in ("p50", "p95", "p99", "max"))
    print(f"   {'route':32s} {'n':>6s} {'fail':>5s} {header}  (client ms | server p99 ms)")
    for route, s in result["client_latency"].items():
        server_p99 = result["server_latency"].get(route, {}).get("p99_ms", float("nan"))
        print(f"   {route:32s} {s['n']:6d} {s['failed_attempts']:5d} {s['p50_ms']:8.1f} {s['p95_ms']:8.1f} "
              f"{s['p99_ms']:8.1f} {s['max_ms']:8.1f}  | {server_p99:.1f}")  # fmt: skip
    v = result["verification"]
    print(f"   verification {'PASSED' if v['passed'] else 'FAILED'}: {v['confirmed_answers']} confirmed "
          f"answers, {v['stored_answers']} stored, {v['lost']} lost, {v['duplicated']} duplicated; "
          f"lists live {v['live_per_list']} completed {v['completed_per_list']}")  # fmt: skip
    for name, ok in v["checks"].items():
        if not ok:
            print(f"   FAILED check {name}: {v['examples']}")
    for detail in result["failures"]:
        print(f"   participant failed: {detail}")
    for route, s in result["client_latency"].items():
        if s["failed_attempts"]:
            print(f"   {route}: failed attempts by status (0 = no answer) {s['failed_statuses']}")
    for line in result["server_errors"]:
        print(f"   server: {line}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=LoadConfig.participants)
    add_server_arguments(parser, workers=LoadConfig.workers, threads=LoadConfig.threads)
    parser.add_argument("--think-scale", type=float, default=LoadConfig.think_scale,
                        help="multiplies every think time (0.05 for a quick run)")  # fmt: skip
    parser.add_argument("--ramp-s", type=float, default=LoadConfig.ramp_s)
    parser.add_argument("--max-duration-s", type=float, default=LoadConfig.max_duration_s)
    parser.add_argument("--seed", type=int, default=LoadConfig.seed)
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "out" / "load.json")
    args = parser.parse_args(argv)
    config = LoadConfig(
        participants=args.participants,
        databases=args.db,
        workers=args.workers,
        threads=args.threads,
        think_scale=args.think_scale,
        ramp_s=args.ramp_s,
        max_duration_s=args.max_duration_s,
        seed=args.seed,
    )
    print(f"load: {config.participants} participants on {', '.join(config.databases)}; gunicorn "
          f"{config.workers} workers x {config.threads} threads; think scale {config.think_scale}; "
          f"{machine_line()}")  # fmt: skip
    results = []
    with tempfile.TemporaryDirectory(prefix="study-load-") as tmp:
        workdir = Path(tmp)
        stimuli_dir = write_stimulus_folder(workdir / "stimuli", study_id="load").parent
        for kind in config.databases:
            result = run_database(kind, config, stimuli_dir, workdir)
            print_result(result)
            results.append(result)
    report = {
        "config": asdict(config),
        "machine": machine(),
        "results": results,
    }
    write_report(args.out, report)
    print(f"\nwrote {args.out}")
    if not all(r["verification"]["passed"] and not r["failures"] for r in results):
        return 1
    return 0 if all(r["submit_p99_target_met"] for r in results) else 2


if __name__ == "__main__":
    sys.exit(main())
