"""The ``coboguider`` command line."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from coboguider.cli.options import CommandParser, add_bag_options, add_trace_options, body_args
from coboguider.errors import CoboGuiderError, UsageError

if TYPE_CHECKING:  # the sub-commands import what they run when they run it
    from coboguider.offline.replay.summary import ReplaySummary


def _bench(args: argparse.Namespace) -> int:
    from coboguider.tools.bench.step_cost import format_report, run_bench

    if args.soak:
        from coboguider.tools.soak import format_soak, run_soak

        print(format_soak(run_soak(minutes=max(args.minutes))))
        return 0
    if args.live:
        from coboguider.tools.bench.live_latency import run_live_bench
        from coboguider.tools.bench.loop_cost import format_loop_cost, run_loop_cost
        from coboguider.tools.bench.stop_time import run_stop_bench

        print(format_loop_cost(run_loop_cost()))
        print(run_live_bench(args.duration))
        print(run_stop_bench())
        return 0
    if args.guard:
        from coboguider.tools.bench.guard_faults import run_guard_bench

        print(run_guard_bench(args.trials))
        return 0
    if args.mocap:
        from coboguider.tools.bench.mocap_signing import format_mocap_report, run_mocap_bench

        print(format_mocap_report(run_mocap_bench()))
        return 0
    if args.haptic:
        from coboguider.tools.bench.haptic_round_trip import run_haptic_bench

        print(run_haptic_bench())
        return 0
    if args.viewer:
        from coboguider.tools.bench.viewer_cost import run_viewer_bench

        run_viewer_bench(n=args.samples)
        return 0
    if args.audit:
        from coboguider.tools.bench.audit import run_audit_bench

        print(run_audit_bench(minutes=min(args.minutes)))
        return 0
    if args.replay:
        from coboguider.tools.bench.replay_throughput import run_replay_bench

        print(run_replay_bench(tuple(args.minutes)))
        return 0
    print(format_report(run_bench(n=args.samples, seed=args.seed)))
    return 0


def format_summary(summary: ReplaySummary) -> str:
    """Whole-arm and TCP-only metrics side by side, then each method's STOPs by reason."""
    m = summary["metrics"]
    rows = [
        ("minimum distance, m", "min_distance_m", "{:.3f}"),
        ("time inside PDD, s", "time_in_pdd_s", "{:.2f}"),
        ("time in WARN, s", "time_warn_s", "{:.2f}"),
        ("time in STOP, s", "time_stop_s", "{:.2f}"),
        ("PSD breaches", "psd_breaches", "{}"),
        ("WARN onsets", "warn_onsets", "{}"),
        ("missing data, s", "missing_data_s", "{:.2f}"),
    ]
    lines = [f"{'':24s} {'whole arm':>12s} {'TCP only':>12s}"]
    for label, key, fmt in rows:
        cells = [fmt.format(m[k][key]) if m[k][key] is not None else "-" for k in ("whole_arm", "tcp_only")]
        lines.append(f"{label:24s} {cells[0]:>12s} {cells[1]:>12s}")
    lines.append("minimum distance per link, m (whole arm):")
    for link, value in m["whole_arm"]["min_distance_per_link_m"].items():
        lines.append(f"  {link:20s} {'-' if value is None else f'{value:.3f}'}")
    for method, label in (("whole_arm", "whole arm"), ("tcp_only", "TCP only")):
        if method in summary.get("stops", {}):
            lines.append(f"{label}: {summary['stops'][method]['text']}")
    for worker, t_r in summary.get("reaction_times", {}).items():
        lines.append(f"reaction time t_r of {worker}: {t_r['reaction_time_s']:.4f} s ({t_r['source']})")
    if "compute_path" in summary:
        lines.append(summary["compute_path"])
    if m["whole_arm"]["valid_samples"] == 0:
        lines.append("no sample had data from every input (all missing): no distance was measured")
    return "\n".join(lines)


def _replay(args: argparse.Namespace) -> int:
    from coboguider.config import load_config
    from coboguider.offline.replay import replay, replay_as_recorded

    config = _with_flags(load_config(args.config), args)
    if args.as_recorded:
        if args.config is None:  # the recording's own configuration
            from coboguider.config import config_from_dict
            from coboguider.recording import read_session

            recorded = read_session(args.robot).config
            if recorded is None:
                raise UsageError(
                    f"{args.robot}: its session.json has no configuration: --as-recorded "
                    f"re-runs a recording that coboguider run or demo made"
                )
            config = config_from_dict(dict(recorded))
        comparison = replay_as_recorded(args.robot, config, args.out)
        print(
            f"{comparison['steps']} live steps re-run with the samples they used: "
            f"{comparison['level_mismatches']} level mismatches, largest distance difference "
            f"{comparison['max_distance_difference_m']:.2e} m, {comparison['samples_not_found']} samples not found"
        )
        print(f"outputs in {args.out}: assessment.csv, comparison.json")
        return 0
    if not args.body:
        raise SystemExit("coboguider replay: --body is required (or --as-recorded with a recording folder)")
    summary = replay(
        args.robot,
        body_args(args.body),
        config,
        args.out,
        skip_bad_rows=args.skip_bad_rows,
        retime=args.retime,
        rate_hz=args.rate,
        mocap_frame=args.mocap_frame,
        progress=not args.quiet,
        plot=not args.no_plot,
        robot_topic=args.robot_topic,
        time=args.time,
    )
    print(format_summary(summary))
    for name, info in [("robot", summary["inputs"]["robot"])] + list(summary["inputs"]["bodies"].items()):
        if info["skipped_rows"]:
            print(f"warning: {name} trace: skipped rows {info['skipped_rows']}")
        if info["derived_velocity"]:
            print(f"note: {name} trace has no velocities; derived by smoothed differentiation")
    plot = "" if args.no_plot else ", distance.png"
    print(f"outputs in {args.out}: assessment.csv, events.csv, summary.json{plot}")
    return 0


def _with_flags(config, args: argparse.Namespace):
    """The configuration with the command line's switches applied (``--tcp-only``): the
    configuration stays the only switch the monitor, the recorder and the viewer read."""
    return config.with_robot(tcp_only=True) if getattr(args, "tcp_only", False) else config


def _viewer(args: argparse.Namespace, config):
    """A live meshcat viewer when ``--view`` was given (loopback only unless --view-host)."""
    if not args.view:
        return None
    from coboguider.viewer.live_view import LiveViewer

    viewer = LiveViewer(config, host=args.view_host)
    viewer.start()
    return viewer


def _demo(args: argparse.Namespace) -> int:
    from coboguider.offline.replay import replay
    from coboguider.tools.demo import demo_config, format_demo, run_demo

    print(f"CoboGuider demo: emulated UR10, RecyGlide and mocap for {args.duration:.0f} s (Ctrl-C ends it early)")
    config = _with_flags(demo_config(), args)
    viewer = _viewer(args, config)
    try:
        result = run_demo(args.duration, args.out, seed=args.seed, config=config, viewer=viewer)
    finally:
        if viewer is not None:
            viewer.close()
    print(format_demo(result))
    rec = result.recording
    summary = replay(rec / "robot.csv", rec / "bodies.csv", demo_config(), rec / "replay", plot=True)
    print("\nreplay of the recording (both methods on the same data):")
    print(format_summary(summary))
    print(f"events: {rec / 'replay' / 'events.csv'}; plot: {rec / 'replay' / 'distance.png'}")
    return 0


def _run(args: argparse.Namespace) -> int:
    import signal
    import time

    from coboguider.config import load_config
    from coboguider.live import Cell
    from coboguider.tools.demo import format_demo, result_of

    config = _with_flags(load_config(args.config), args)
    folder = Path(args.out) if args.out else Path("recordings") / time.strftime("run-%Y%m%d-%H%M%S")
    viewer = _viewer(args, config)
    try:
        with Cell(
            config,
            folder,
            auto_resume=args.auto_resume,
            viewer=viewer,
            session={"kind": "cell", "config_file": str(args.config)},
        ) as cell:
            ending = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)  # Ctrl-C, a service manager, a closed terminal
            previous = {sig: signal.signal(sig, lambda *_: cell.stop()) for sig in ending}
            print(f"CoboGuider monitoring {config.robot.host}; recording to {folder}; Ctrl-C stops")
            try:
                stats = cell.run(args.duration)
            finally:
                for sig, handler in previous.items():
                    signal.signal(sig, handler)
            print(format_demo(result_of(cell, stats)))
    finally:
        if viewer is not None:
            viewer.close()
    missing = [what for what, n in (("robot", stats.robot_samples), ("body (mocap)", stats.body_samples)) if n == 0]
    if missing:
        print(f"coboguider run: no {' and no '.join(missing)} data ever arrived", file=sys.stderr)
        return 3
    return 0


def _keygen(args: argparse.Namespace) -> int:
    from coboguider.io.mocap.keys import add_key, new_key_ring, write_key_file

    if args.add:
        ring = add_key(args.path, args.key_id)
        print(
            f"{args.path}: key {args.key_id} added beside {[k for k in ring.key_ids if k != args.key_id]}; "
            f"give the bridge --key-id {args.key_id}, then remove the old key's line"
        )
        return 0
    try:
        write_key_file(args.path, new_key_ring(args.key_id))
    except FileExistsError:
        raise UsageError(f"{args.path} exists; not overwritten (use --add for a change-over)") from None
    print(
        f"{args.path}: key {args.key_id} written (mode 0600); set [mocap] key_file to it and give the "
        "bridge the same file"
    )
    return 0


def _guard(args: argparse.Namespace) -> int:
    from coboguider.config import load_config
    from coboguider.io.robot.guard import cell_guard

    sys.stdout.write(cell_guard(load_config(args.config).robot))
    return 0


def _view(args: argparse.Namespace) -> int:
    from coboguider.config import load_config

    config = load_config(args.config)
    if not (Path(args.recording) / "assessment.csv").exists():
        raise UsageError(
            f"{args.recording} has no assessment.csv: replay its traces into it first "
            f"(coboguider replay {Path(args.recording) / 'robot.csv'} --body "
            f"{Path(args.recording) / 'bodies.csv'} --out {Path(args.recording) / 'replay'}), "
            f"then view {Path(args.recording) / 'replay'}"
        )
    if args.html:
        from coboguider.viewer.playback import export_html

        export = export_html(args.recording, args.html, config=config, fps=args.fps)
        print(
            f"wrote {export.path} ({export.frames} frames, {export.size_bytes / 1e6:.1f} MB): "
            "open it from disk, no server or network needed"
        )
        return 0
    import time

    from coboguider.viewer.playback import play

    playback = play(args.recording, config=config, fps=args.fps, host=args.view_host)
    try:
        print("Ctrl-C to quit")
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        playback.close()
    return 0


def _add_view_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--view", action="store_true", help="show the fields live in meshcat (a browser page)")
    p.add_argument("--view-host", default="127.0.0.1", help="address meshcat listens on (loopback only by default)")


def build_parser() -> argparse.ArgumentParser:
    from coboguider import __version__
    from coboguider.io.mocap.keys import DEFAULT_KEY_ID

    parser = CommandParser(
        prog="coboguider",
        description="CoboGuider: a whole-arm Haptic Potential Field "
        "safety monitor for human-robot collaboration (a warning layer on top of the "
        "robot's certified safety functions, not one of them).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=CommandParser)
    bench = commands.add_parser("bench", help="time the monitor step against its baselines")
    bench.add_argument("--samples", type=int, default=5000, help="random samples per variant")
    bench.add_argument("--seed", type=int, default=0)
    bench.add_argument("--replay", action="store_true", help="replay throughput and memory instead")
    bench.add_argument(
        "--audit",
        action="store_true",
        help="audit throughput on 1 and 2 workers and a sweep point's cost, against replay "
        "(2 recordings of the shortest --minutes)",
    )
    bench.add_argument("--live", action="store_true", help="live loop latency on the emulated cell instead")
    bench.add_argument("--viewer", action="store_true", help="monitor step with the live viewer on vs off")
    bench.add_argument(
        "--guard",
        action="store_true",
        help="each fault of the monitor -> the robot leaves normal running, with the heartbeat guard vs without "
        "(root: network namespaces)",
    )
    bench.add_argument("--trials", type=int, default=20, help="trials per fault of --guard")
    bench.add_argument(
        "--mocap",
        action="store_true",
        help="mocap datagram cost: tag check, parse and receiver step, signed vs unsigned",
    )
    bench.add_argument(
        "--haptic", action="store_true", help="bracelet firmware core vs Python emulator: round trips over a pty"
    )
    bench.add_argument(
        "--soak", action="store_true", help="soak run of the emulated cell for the longest --minutes (default 10)"
    )
    bench.add_argument(
        "--duration",
        type=float,
        default=20.0,
        help="least seconds per --live layout (each runs until 1000 cues, <= 180 s)",
    )
    bench.add_argument(
        "--minutes",
        type=float,
        nargs="+",
        default=[1.0, 10.0],
        help="trace lengths for --replay; soak length for --soak",
    )
    bench.set_defaults(func=_bench)
    demo = commands.add_parser("demo", help="the live monitor on an emulated cell (no hardware)")
    demo.add_argument("--duration", type=float, default=20.0, help="run time, s")
    demo.add_argument("--out", help="recording folder (default recordings/demo-<time>)")
    demo.add_argument("--seed", type=int, default=0, help="seed of the simulated worker")
    demo.add_argument("--tcp-only", action="store_true", help="the paper's TCP-only method")
    _add_view_options(demo)
    demo.set_defaults(func=_demo)
    run = commands.add_parser("run", help="the live monitor on a real cell")
    run.add_argument("--config", required=True, help="cell configuration TOML (robot IP, serial port, UDP port)")
    run.add_argument("--out", help="recording folder (default recordings/run-<time>)")
    run.add_argument("--duration", type=float, help="stop after this long, s (default: until Ctrl-C)")
    run.add_argument("--tcp-only", action="store_true", help="the paper's TCP-only method")
    run.add_argument(
        "--auto-resume",
        action="store_true",
        help="when the separation is restored, continue a program CoboGuider paused or unlock "
        "its protective stop (SSM cells only; a safeguard output is always released)",
    )
    _add_view_options(run)
    run.set_defaults(func=_run)
    guard = commands.add_parser(
        "guard", help="print the URScript heartbeat guard for the cell's program (docs/cell-setup.md)"
    )
    guard.add_argument("--config", required=True, help="cell configuration TOML ([robot.heartbeat])")
    guard.set_defaults(func=_guard)
    keygen = commands.add_parser("keygen", help="write a mocap key file (mode 0600) that signs the datagrams")
    keygen.add_argument("path", help="key file to write (refused if it exists, unless --add)")
    keygen.add_argument(
        "--key-id",
        type=int,
        choices=range(256),
        default=DEFAULT_KEY_ID,
        metavar="N",
        help=f"id of the key, 0..255 (default {DEFAULT_KEY_ID})",
    )
    keygen.add_argument(
        "--add", action="store_true", help="add a new key to an existing one-key file (a change-over: both accepted)"
    )
    keygen.set_defaults(func=_keygen)
    view = commands.add_parser("view", help="play a recording in meshcat, or export it as one HTML page")
    view.add_argument(
        "recording",
        help="recording folder (robot.csv, bodies.csv, assessment.csv), or a replay's output folder inside one",
    )
    view.add_argument("--html", help="write a self-contained HTML page instead of serving")
    view.add_argument("--config", help="cell configuration TOML (default: embedded defaults)")
    view.add_argument("--fps", type=float, default=30.0, help="animation frames per second")
    view.add_argument("--view-host", default="127.0.0.1", help="address meshcat listens on (loopback only by default)")
    view.set_defaults(func=_view)
    rp = commands.add_parser("replay", help="run the monitor over recorded traces")
    rp.add_argument(
        "robot",
        help="robot trace CSV (ur_rtde's or UR's RTDE client's recorder, or timestamp,q0..q5[,qd0..qd5]), "
        "a ROS bag (ROS 2 folder, .mcap, .db3, ROS 1 .bag), or a recording folder with --as-recorded",
    )
    rp.add_argument(
        "--as-recorded",
        action="store_true",
        help="re-run a live recording's steps exactly (same times, same samples) and compare",
    )
    rp.add_argument(
        "--body",
        action="append",
        metavar="NAME=FILE",
        help="body trace per part (repeatable), or one CSV with a part column; "
        "for a bag NAME=TOPIC (PoseStamped or TransformStamped, mocap frame)",
    )
    rp.add_argument(
        "--config",
        help="cell configuration TOML (default: embedded defaults; with --as-recorded "
        "the recording's own, from its session.json)",
    )
    rp.add_argument("--tcp-only", action="store_true", help="assessment.csv from the paper's TCP-only method")
    rp.add_argument("--out", required=True, help="output folder")
    add_trace_options(rp)
    add_bag_options(rp)
    rp.add_argument("--no-plot", action="store_true", help="do not write distance.png")
    rp.set_defaults(func=_replay)
    from coboguider.experiments.study import add_parser as add_study_parser

    add_study_parser(commands)
    from coboguider.experiments.reaction_time import add_parser as add_reaction_time_parser

    add_reaction_time_parser(commands)
    from coboguider.cli.calibrate import add_parser as add_calibration_parser

    add_calibration_parser(commands)
    from coboguider.cli.audit import add_parser as add_audit_parser

    add_audit_parser(commands)
    from coboguider.cli.export import add_parser as add_export_parser

    add_export_parser(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The ``coboguider`` command. An error the user can fix (:class:`CoboGuiderError`: a file, the
    configuration, the arguments, a device that does not answer; or the operating system's
    ``OSError``: a missing file, a port in use) is one line on stderr and exit code 2; anything
    else is a bug and surfaces with its traceback."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        return args.func(args)
    except (CoboGuiderError, OSError) as exc:
        print(f"coboguider: error: {exc}", file=sys.stderr)
        return 2
