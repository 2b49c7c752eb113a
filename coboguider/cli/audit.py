"""``coboguider audit RECORDINGS... --out DIR``: the command line of :func:`~coboguider.offline.audit.run.audit`."""

from __future__ import annotations

import argparse

from coboguider.cli.options import add_bag_options, add_trace_options, body_args
from coboguider.offline.replay import CHUNK


def add_parser(commands) -> argparse.ArgumentParser:
    """Add ``audit`` to an ``argparse`` subparsers object; it sets ``func`` to :func:`main`."""
    p = commands.add_parser("audit", help="replay many recordings in parallel (Dask), with parameter sweeps")
    p.add_argument(
        "recordings", nargs="+", help="recording folders (robot.csv, bodies.csv), ROS bags, or globs of them"
    )
    p.add_argument("--out", required=True, help="output folder (audit.parquet/csv, events, report.html, geometry/)")
    p.add_argument("--config", help="cell configuration TOML (default: embedded defaults)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, help="worker processes of the local cluster (default: one per CPU)")
    p.add_argument(
        "--store", help="folder of the kept geometry (default OUT/geometry); on a cluster, storage every worker sees"
    )
    p.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="safety parameter values to evaluate on the kept geometry (repeatable: the grid is "
        "their product), e.g. psd_m=0.2,0.3 or iso.robot_stopping_time_s=0.2,0.4",
    )
    p.add_argument(
        "--chunk-samples",
        type=int,
        default=8 * CHUNK,
        help=f"samples per geometry task (rounded to a multiple of {CHUNK})",
    )
    p.add_argument(
        "--body",
        action="append",
        default=[],
        metavar="NAME=TOPIC",
        help="for the bags: a body part's topic (repeatable; PoseStamped or TransformStamped, mocap frame)",
    )
    add_trace_options(p)
    add_bag_options(p)
    p.set_defaults(func=main)
    return p


def main(args: argparse.Namespace) -> int:
    """Run the audit, write the outputs, print the ranking and the failures; 1 if any failed."""
    import logging

    from coboguider.config import load_config
    from coboguider.offline.audit.report import write_outputs
    from coboguider.offline.audit.run import audit
    from coboguider.offline.audit.sweep import parameter_sets, parse_sweep
    from coboguider.offline.audit.table import closest_first, table_rows
    from coboguider.offline.audit.tasks import AuditSettings

    if not getattr(args, "verbose", False):  # Dask's own progress lines: only its errors
        logging.getLogger("distributed").setLevel(logging.ERROR)
    config = load_config(args.config)
    sets = parameter_sets(parse_sweep(args.sweep), config)
    settings = AuditSettings(
        config,
        retime=args.retime,
        rate_hz=args.rate,
        skip_bad_rows=args.skip_bad_rows,
        mocap_frame=args.mocap_frame,
        chunk_blocks=max(1, round(args.chunk_samples / CHUNK)),
        body_topics=_topics(args.body),
        robot_topic=args.robot_topic,
        time=args.time,
    )
    result = audit(
        args.recordings,
        args.out,
        settings,
        sets,
        scheduler=args.scheduler,
        workers=args.workers,
        store=args.store,
        progress=not args.quiet,
    )
    paths = write_outputs(result, args.out, config.safety.psd_m)
    ranked = closest_first(table_rows(result))
    print(f"{len(result.prepared)} recordings, {len(sets)} parameter set(s); closest approach (whole arm):")
    for r in ranked[:10]:
        print(
            f"  {r.recording:30s} {r.min_distance_m:.3f} m on {r.min_distance_link}, "
            f"{r.psd_breaches} PSD breaches, WARN {r.time_warn_s:.1f} s"
        )
    for failure in result.failures:
        print(f"failed: {failure.recording}: {failure.error}")
    print(f"outputs in {args.out}: {', '.join(sorted(p.name for p in paths.values()))}")
    return 1 if result.failures else 0


def _topics(values: list[str]) -> tuple[tuple[str, str], ...]:
    """``--body NAME=TOPIC`` pairs (none: recordings folders only)."""
    if not values:
        return ()
    pairs = body_args(values)
    if not isinstance(pairs, dict):
        raise SystemExit(f"coboguider audit: --body expects NAME=TOPIC, got {pairs!r}")
    return tuple(pairs.items())
