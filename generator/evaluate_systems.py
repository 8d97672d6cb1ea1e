"""`python -m generator evaluate-systems --reference DIR --system NAME=DIR ... -o OUT`: any systems' BVH
folders scored against natural motion with the field's numerical metrics (systems.py reads, system_scores.py
scores, fgd.py gives the Frechet gesture distance, eval_report.py writes the tables, figures and report.html).
"""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import asdict
from pathlib import Path

from generator.eval_report import definitions, markdown_table, write_report
from generator.evaluate import audio_onset_times_s
from generator.fgd import FGDConfig, load_encoder, save_encoder, train_encoder
from generator.files import write_text_atomic
from generator.progress import progress_bar
from generator.system_scores import ScoreConfig, score_systems
from generator.systems import (
    SystemsError,
    load_audio,
    load_reference,
    load_system,
    parse_system,
    skeleton_mismatch,
)

log = logging.getLogger(__name__)

ONSET_HOP_S = 0.01
ONSET_MIN_GAP_S = 0.1
ENCODER_FILE = "fgd_encoder.pt"


def add_evaluate_systems_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--reference", type=Path, required=True, metavar="DIR",
                        help="folder of natural-motion BVH files (NAME.bvh)")  # fmt: skip
    parser.add_argument("--system", dest="systems", action="append", required=True, metavar="NAME=DIR",
                        help="a system's folder with the same NAME.bvh files; repeat for more")  # fmt: skip
    parser.add_argument(
        "-o", "--out", type=Path, required=True, help="folder for the tables, figures, report"
    )
    parser.add_argument("--audio", type=Path, default=None, metavar="DIR",
                        help="folder with NAME.wav per reference file: adds beat consistency")  # fmt: skip
    parser.add_argument("--fps", type=float, default=None, help="evaluation fps (default: the reference's)")
    parser.add_argument(
        "--fgd-encoder",
        type=Path,
        default=None,
        metavar="PATH",
        help=f"a saved FGD encoder to reuse (default: train one, saved as OUT/{ENCODER_FILE})",
    )
    parser.add_argument(
        "--fgd-train",
        type=Path,
        default=None,
        metavar="DIR",
        help="natural-motion BVH folder to train the FGD encoder on (default: --reference)",
    )
    parser.add_argument(
        "--fgd-epochs", type=int, default=FGDConfig.epochs, help="FGD encoder training epochs"
    )
    parser.add_argument("--seed", type=int, default=FGDConfig.seed, help="seed of the FGD encoder's training")
    parser.add_argument("--no-fgd", action="store_true", help="leave the Frechet gesture distance out")
    parser.add_argument("--speed-bins", type=int, default=ScoreConfig.speed_bins, help="speed histogram bins")
    parser.add_argument("--length-tolerance-s", type=float, default=ScoreConfig.length_tolerance_s,
                        help="how far a system's file may differ in length from the reference's")  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run_evaluate_systems(args: argparse.Namespace) -> int:
    cfg = ScoreConfig(fps=args.fps, speed_bins=args.speed_bins, length_tolerance_s=args.length_tolerance_s)
    specs = [parse_system(s) for s in args.systems]
    seen: set[str] = set()
    for name, _ in specs:
        if name in seen:
            raise SystemsError(f"--system {name}: the name is given twice; each system needs its own name")
        seen.add(name)
    if args.fgd_encoder is not None and not args.fgd_encoder.is_file():
        raise SystemsError(f"{args.fgd_encoder}: no such FGD encoder file (--fgd-encoder)")
    # every input is read and checked before the encoder trains
    reference = load_reference(args.reference)
    systems = {
        name: load_system(name, folder, reference)
        for name, folder in progress_bar(specs, enabled=not args.no_progress, desc="systems", unit="system")
    }
    onsets = None
    if args.audio is not None:
        speech = load_audio(args.audio, list(reference))
        onsets = {
            n: audio_onset_times_s(s.samples, sr=s.sr, hop_s=ONSET_HOP_S, min_gap_s=ONSET_MIN_GAP_S)
            for n, s in speech.items()
        }
    encoder = None
    if args.fgd_encoder is not None:
        encoder = load_encoder(args.fgd_encoder)
    elif not args.no_fgd:
        train_dir = args.fgd_train or args.reference
        natural = reference if args.fgd_train is None else load_reference(train_dir)
        first = next(iter(reference.values()))
        for motion in natural.values():
            if diff := skeleton_mismatch(first.skeleton, motion.skeleton):
                raise SystemsError(
                    f"{motion.source}: --fgd-train file on another skeleton than {first.source}: {diff}"
                )
        fgd_cfg = FGDConfig(epochs=args.fgd_epochs, seed=args.seed)
        log.info("training the FGD encoder on %d files of %s", len(natural), train_dir)
        encoder = train_encoder(list(natural.values()), fgd_cfg, source=str(train_dir))
        args.out.mkdir(parents=True, exist_ok=True)
        save_encoder(encoder, args.out / ENCODER_FILE)
        log.info("saved the FGD encoder as %s", args.out / ENCODER_FILE)
    scores = score_systems(reference, systems, cfg=cfg, onsets_s=onsets, encoder=encoder)
    audio = None if args.audio is None else str(args.audio)
    notes = definitions(scores, cfg, reference=str(args.reference), audio=audio, encoder=encoder,
                        onset_hop_s=ONSET_HOP_S, onset_min_gap_s=ONSET_MIN_GAP_S)  # fmt: skip
    if encoder is None:
        notes[-1] = "fgd: not computed (--no-fgd)."
    write_report(args.out, scores, title="Numerical evaluation of systems", notes=notes)
    settings = {
        "reference": str(args.reference),
        "systems": {name: str(folder) for name, folder in specs},
        "audio": None if args.audio is None else str(args.audio),
        "fps": scores.fps,
        "config": asdict(cfg),
        "speed_top_u_per_s": float(scores.speed_edges[-1]),
        "onsets": {"hop_s": ONSET_HOP_S, "min_gap_s": ONSET_MIN_GAP_S},
        "fgd": None if encoder is None else {"config": asdict(encoder.cfg), "training": encoder.training},
    }
    write_text_atomic(args.out / "evaluate_systems.json", json.dumps(settings, indent=2) + "\n")
    print(markdown_table(scores.table))
    print(f"report: {args.out / 'report.html'}")
    return 0
