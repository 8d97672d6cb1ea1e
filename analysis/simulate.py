"""The simulate command: a simulated ratings export of any protocol, its data dictionary and its config.

`python -m analysis simulate OUT.csv --protocol sliders ...` (or `python -m analysis.simulate`, the same
code path through analysis.cli) writes OUT.csv, OUT.dictionary.json and OUT.config.json.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import replace
from pathlib import Path

from analysis.cli import Command, run_command
from analysis.protocols import PAIRWISE, PROTOCOLS, SIDE_BY_SIDE, SLIDERS, dictionary_dict, dictionary_path
from analysis.simulation.common import SimulationError
from analysis.simulation.pairwise import PairwiseConfig, simulate_pairwise
from analysis.simulation.side_by_side import SimulationConfig, no_effect, side_by_side_design, simulate_study
from analysis.simulation.sliders import SliderConfig, simulate_sliders

log = logging.getLogger("analysis.simulate")
Config = SimulationConfig | SliderConfig | PairwiseConfig
CONFIGS: dict[str, type] = {SIDE_BY_SIDE: SimulationConfig, SLIDERS: SliderConfig, PAIRWISE: PairwiseConfig}


def protocol_of(config: Config) -> str:
    return next(p for p, cls in CONFIGS.items() if isinstance(config, cls))


def simulate(config: Config):
    """The simulated export (a DataFrame in the export's layout) of any protocol's config."""
    if isinstance(config, SliderConfig):
        return simulate_sliders(config)
    if isinstance(config, PairwiseConfig):
        return simulate_pairwise(config)
    return simulate_study(config)


def design_of(config: Config):
    return side_by_side_design(config) if isinstance(config, SimulationConfig) else config.design()


def config_dict(config: Config) -> dict:
    """The JSON form written beside the CSV: the protocol, then the config's fields."""
    return {"protocol": protocol_of(config), **config.to_dict()}


def config_from_dict(values: dict, *, source: str = "config") -> Config:
    """Inverse of config_dict."""
    values = dict(values)
    protocol = values.pop("protocol", SIDE_BY_SIDE)
    if protocol not in CONFIGS:
        raise SimulationError(f"{source}: protocol {protocol!r} is not one of {', '.join(PROTOCOLS)}")
    try:
        return CONFIGS[protocol].from_dict(values)
    except TypeError as exc:
        raise SimulationError(f"{source}: {exc}") from None


def write_simulated_export(config: Config, path: Path) -> tuple[Path, Path, Path]:
    """Write the export CSV and, beside it, its data dictionary (.dictionary.json) and .config.json."""
    path.parent.mkdir(parents=True, exist_ok=True)
    simulate(config).to_csv(path, index=False)
    dictionary = dictionary_path(path)
    dictionary.write_text(json.dumps(dictionary_dict(design_of(config)), indent=2) + "\n")
    config_path = path.with_suffix(".config.json")
    config_path.write_text(json.dumps(config_dict(config), indent=2) + "\n")
    return path, dictionary, config_path


def _names(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


def _numbers(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(t) for t in _names(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of numbers: {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="CSV to write; .dictionary.json and .config.json go beside it")
    parser.add_argument("--protocol", choices=PROTOCOLS, default=None, help="default side-by-side")
    parser.add_argument("--config", type=Path, help="a .config.json written by an earlier simulation")
    parser.add_argument(
        "--participants", type=int, help="participants (default 20, 125 sliders, 40 pairwise)"
    )
    parser.add_argument("--trials", type=int, help="side-by-side trials per participant (default 15)")
    parser.add_argument("--pages", type=int, help="slider pages per participant (default 10)")
    parser.add_argument("--per-page", type=int, help="slider conditions per page (default all)")
    parser.add_argument("--repeats", type=int, help="pairwise: times each participant judges each pair")
    parser.add_argument("--conditions", type=_names, help="comma-separated condition names")
    parser.add_argument(
        "--effects",
        type=_numbers,
        help="one number per condition: side-by-side shifts, slider means (0..100), pairwise strengths",
    )
    parser.add_argument("--references", type=_names, help="hidden reference conditions (sliders, pairwise)")
    parser.add_argument("--forced-choice", action="store_true", help="pairwise: +1/-1 answers only")
    parser.add_argument("--excluded", type=int, help="participants failing the attention checks (excluded)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--no-effect", action="store_true", help="every condition effect zero")


def build_config(args: argparse.Namespace) -> Config:
    """The config the options describe: --config's file (or the protocol's defaults), then the options."""
    if args.config is not None:
        config = config_from_dict(
            json.loads(args.config.read_text(encoding="utf-8")), source=str(args.config)
        )
        if args.protocol is not None and args.protocol != protocol_of(config):
            raise SimulationError(
                f"--protocol {args.protocol} but {args.config} is a {protocol_of(config)} study"
            )
    else:
        config = CONFIGS[args.protocol or SIDE_BY_SIDE]()
    changes: dict[str, object] = {}
    for option, field_name in (
        ("participants", "n_participants"),
        ("excluded", "n_excluded"),
        ("seed", "seed"),
    ):
        if getattr(args, option) is not None:
            changes[field_name] = getattr(args, option)
    for option, field_name, protocol in (("trials", "n_trials", SIDE_BY_SIDE), ("pages", "n_pages", SLIDERS),
                                         ("per_page", "per_page", SLIDERS), ("repeats", "repeats", PAIRWISE),
                                         ("references", "reference_conditions", SLIDERS)):  # fmt: skip
        value = getattr(args, option)
        if value is None:
            continue
        if option == "references" and isinstance(config, PairwiseConfig):
            protocol = PAIRWISE
        if protocol_of(config) != protocol:
            raise SimulationError(f"--{option.replace('_', '-')} applies to {protocol} studies only")
        changes[field_name] = value
    if args.forced_choice:
        if not isinstance(config, PairwiseConfig):
            raise SimulationError("--forced-choice applies to pairwise studies only")
        changes["forced_choice"] = True
    if args.conditions is not None:
        changes["conditions"] = args.conditions
        if args.effects is None and not isinstance(config, SimulationConfig):
            raise SimulationError("--conditions needs --effects: one number per condition")
    if args.effects is not None:
        if isinstance(config, SimulationConfig):
            changes["effects"] = tuple((q, args.effects) for q in config.questions)
        else:
            changes["means" if isinstance(config, SliderConfig) else "strengths"] = args.effects
    if (
        args.conditions is not None
        and "reference_conditions" not in changes
        and not isinstance(config, SimulationConfig)
    ):
        changes["reference_conditions"] = tuple(
            c for c in config.reference_conditions if c in args.conditions
        )
    config = replace(config, **changes)
    if args.no_effect:
        config = no_effect(config) if isinstance(config, SimulationConfig) else config.no_effect()
    return config


def run(args: argparse.Namespace) -> None:
    config = build_config(args)
    csv_path, dictionary, config_path = write_simulated_export(config, args.out)
    log.info(
        "wrote %s (%s, %d participants), %s and %s",
        csv_path,
        protocol_of(config),
        config.n_participants,
        dictionary,
        config_path,
    )


COMMAND = Command(
    name="simulate",
    help="write a simulated ratings export (docs/export.md) of any protocol to rehearse the analysis",
    add_arguments=add_arguments,
    run=run,
)


def main(argv: list[str] | None = None) -> int:
    return run_command(COMMAND, argv, prog="python -m analysis.simulate")


if __name__ == "__main__":
    sys.exit(main())
