"""``coboguider reaction-time`` (and ``... report``): the command line of the protocol."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from coboguider.config import MODELS_DIR, load_config
from coboguider.errors import CoboGuiderError, UsageError
from coboguider.experiments.reaction_time.config_file import DEFAULT_PERCENTILE, chosen_reaction_time, write_config
from coboguider.experiments.reaction_time.demo import run_demo
from coboguider.experiments.reaction_time.plots import write_plots
from coboguider.experiments.reaction_time.protocol import Protocol
from coboguider.experiments.reaction_time.run import format_run, run_cell
from coboguider.experiments.reaction_time.trials import (
    PAPER,
    SUMMARY_FILE,
    TRIALS_FILE,
    TrialResult,
    format_report,
    read_trials,
    summaries,
    summary_dict,
)

DEFAULT_CONFIG = MODELS_DIR / "ur10_reaction_time.toml"


def add_parser(commands) -> argparse.ArgumentParser:
    """Add ``reaction-time`` (run the protocol) and ``reaction-time report DIR...`` to an
    ``argparse`` subparsers object; each sets ``func`` to :func:`main_run` / :func:`main_report`."""
    p = commands.add_parser("reaction-time", help="measure the worker's reaction time to the bracelet (paper sec. IV)")
    add_run_arguments(p)
    sub = p.add_subparsers(dest="reaction_time_command")
    report = sub.add_parser("report", help="summarise trials.csv files of several participants")
    report.add_argument("dirs", nargs="+", help="run folders (or trials.csv files)")
    report.add_argument("--out", default="reaction-time-report", help="folder for the plots and summary.json")
    report.add_argument("--config", default=str(DEFAULT_CONFIG), help="configuration copied by --write-config")
    add_write_config_arguments(report)
    report.add_argument("--no-plots", action="store_true", help="no PNG figures")
    report.set_defaults(func=main_report)
    return p


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--participant", help="participant ID (letters, digits, _ . -)")
    p.add_argument("--trials", type=int, default=10, help="trials (default 10, as the paper)")
    p.add_argument(
        "--config",
        default=str(DEFAULT_CONFIG),
        help="cell configuration TOML (default models/ur10_reaction_time.toml: PSD 0.20 m, HAD 0.40 m)",
    )
    p.add_argument("--speed", type=float, default=0.05, help="TCP approach speed, m/s")
    p.add_argument("--return-speed", type=float, default=0.2, help="TCP speed back to the start pose, m/s")
    p.add_argument("--standoff", type=float, default=0.10, help="approach target: TCP this far above the hand, m")
    p.add_argument("--timeout", type=float, default=3.0, help="no reaction this long after the onset, s")
    p.add_argument("--stimulus-intensity", type=float, default=1.0, help="lowest WARN intensity, 0..1")
    p.add_argument("--out", help="run folder (default recordings/reaction-time-<participant>-<time>)")
    p.add_argument("--tcp-only", action="store_true", help="the paper's TCP-only distance")
    p.add_argument("--demo", action="store_true", help="against the emulated cell with a simulated hand")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated hand (--demo)")
    p.add_argument("--demo-host", default="127.0.0.1", help="loopback address of the emulators (--demo)")
    add_write_config_arguments(p)
    p.add_argument("--no-plots", action="store_true", help="no PNG figures")
    p.set_defaults(func=main_run)


def add_write_config_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--write-config",
        metavar="OUT.toml",
        help="write --config with the worker's measured t_r (its [[worker]] table)",
    )
    p.add_argument(
        "--percentile",
        type=float,
        default=DEFAULT_PERCENTILE,
        help=f"the percentile of the measured reaction times written (default {DEFAULT_PERCENTILE:g})",
    )
    p.add_argument("--worker", help="the [[worker]] to write it to (default: the configuration's only worker)")


def _write_config(args: argparse.Namespace, trials: list[TrialResult]) -> None:
    """``--write-config``: the chosen percentile of ``trials`` into the worker's table."""
    chosen = chosen_reaction_time(trials, args.percentile)
    out = write_config(args.config, args.write_config, chosen, args.worker)
    print(f"wrote {out} (reaction_time_s = {chosen.reaction_time_s:.4f}: {chosen.note})")


def main_run(args: argparse.Namespace) -> int:
    """``coboguider reaction-time``: run the protocol, print the result."""
    if not args.participant:
        raise UsageError("--participant is required to run the protocol")
    config = load_config(args.config)
    if args.tcp_only:
        config = config.with_robot(tcp_only=True)
    protocol = Protocol(
        trials=args.trials,
        speed_m_s=args.speed,
        return_speed_m_s=args.return_speed,
        standoff_m=args.standoff,
        reaction_timeout_s=args.timeout,
        stimulus_intensity=args.stimulus_intensity,
    )
    folder = (
        Path(args.out)
        if args.out
        else Path("recordings") / time.strftime(f"reaction-time-{args.participant}-%Y%m%d-%H%M%S")
    )
    print(
        f"reaction-time protocol: participant {args.participant}, {args.trials} trials, approach "
        f"{args.speed} m/s, HAD {config.safety.fixed_d_ha_m} m, PSD {config.safety.psd_m} m"
        f"{' (emulated cell, simulated hand)' if args.demo else ''}; trials go to {folder / TRIALS_FILE}",
        flush=True,
    )
    if config.safety.fixed_d_ha_m is None:
        print("warning: the configuration has no fixed_d_ha_m: HAD follows eq. 3, not the paper's constant 0.40 m")
    if args.demo:
        result = run_demo(
            config, protocol, args.participant, folder, seed=args.seed, host=args.demo_host, plots=not args.no_plots
        )
    else:
        result = run_cell(config, protocol, args.participant, folder, plots=not args.no_plots)
    print(format_run(result))
    if args.write_config:
        _write_config(args, result.trials)
    return 0


def main_report(args: argparse.Namespace) -> int:
    """``coboguider reaction-time report DIR...``: statistics over several participants' trials."""
    trials: list[TrialResult] = []
    folders: dict[str, Path] = {}
    for d in args.dirs:
        path = Path(d)
        these = read_trials(path)
        folder = path if path.is_dir() else path.parent
        for t in these:
            folders.setdefault(t.participant, folder)
        trials += these
    per, overall = summaries(trials)
    print(format_report(per, overall))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / SUMMARY_FILE).write_text(
        json.dumps(
            {"participants": [summary_dict(s) for s in per], "overall": summary_dict(overall), "paper": PAPER}, indent=1
        )
        + "\n"
    )
    if not args.no_plots and overall.measured:
        threshold = load_config(args.config).safety.hand_speed_threshold_m_s
        for path in write_plots(per, trials, folders, out, threshold):
            print(f"wrote {path}")
    if args.write_config:
        _write_config(args, trials)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m coboguider.experiments.reaction_time ...`` (the same as ``coboguider reaction-time ...``)."""
    parser = argparse.ArgumentParser(
        prog="python -m coboguider.experiments.reaction_time", description=__doc__.split("\n\n")[0]
    )
    commands = parser.add_subparsers(dest="command", required=True)
    add_parser(commands)
    args = parser.parse_args(["reaction-time", *(argv if argv is not None else sys.argv[1:])])
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM ends the run like Ctrl-C
    try:
        return args.func(args)
    except (CoboGuiderError, OSError) as exc:
        print(f"coboguider reaction-time: error: {exc}", file=sys.stderr)
        return 2
