"""The audit's tables: one row per recording x method x parameter set, and every episode.

``audit.parquet`` / ``audit.csv`` columns: ``recording``, ``method`` (``whole_arm`` or
``tcp_only``), ``parameter_set`` and one column per swept parameter, ``samples``,
``duration_s``, ``min_distance_m`` with its ``min_distance_link`` and ``min_distance_body``,
``min_distance_<link>_m`` per link, ``time_in_pdd_s``, ``psd_breaches``, ``time_warn_s``,
``warn_onsets``, ``time_stop_s``, ``stop_onsets``, ``missing_data_s``. Distances in m, times
in s; a minimum over no valid sample is empty. ``events.parquet`` / ``events.csv``: the WARN,
STOP, PSD-breach and missing-data episodes of every row, as in a replay's ``events.csv`` (with
the reason's text and ``reason_kind``).
``failures.csv``: the recordings that could not be audited, with the reason.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TypedDict

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from coboguider.core.reasons import ReasonKind
from coboguider.offline.audit.run import AuditResult
from coboguider.offline.audit.sweep import DEFAULT
from coboguider.offline.replay import EventKind, Method

TABLE, EVENTS, FAILURES = "audit", "events", "failures.csv"


def _finite(value: float) -> float | None:
    """The value, or None where it is not finite (an empty cell)."""
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class AuditRow:
    """One row of the audit table: a recording under one parameter set, one method. Distances
    in m (None: no valid sample), times in s.

    Attributes:
        recording, method, parameter_set: what the row is of.
        swept: the value of every swept parameter in this set (None: the configuration's), by key.
        samples, duration_s: the time base's length, samples and s.
        min_distance_m, min_distance_link, min_distance_body: the closest approach and its pair
            ("" without one).
        min_distance_per_link_m: the closest approach to each link of the audit, by link.
        time_in_pdd_s, psd_breaches, time_warn_s, warn_onsets, time_stop_s, stop_onsets,
        missing_data_s: the method's metrics (:class:`~coboguider.offline.replay.MethodMetrics`).
    """

    recording: str
    method: Method
    parameter_set: str
    swept: dict[str, float | str | None]
    samples: int
    duration_s: float
    min_distance_m: float | None
    min_distance_link: str
    min_distance_body: str
    min_distance_per_link_m: dict[str, float | None]
    time_in_pdd_s: float
    psd_breaches: int
    time_warn_s: float
    warn_onsets: int
    time_stop_s: float
    stop_onsets: int
    missing_data_s: float

    def columns(self) -> dict[str, object]:
        """The row as the table's columns, in the order of the module docstring."""
        row: dict[str, object] = {
            "recording": self.recording,
            "method": self.method,
            "parameter_set": self.parameter_set,
        }
        row.update(self.swept)
        row.update(
            {
                "samples": self.samples,
                "duration_s": self.duration_s,
                "min_distance_m": self.min_distance_m,
                "min_distance_link": self.min_distance_link,
                "min_distance_body": self.min_distance_body,
            }
        )
        row.update({f"min_distance_{link}_m": d for link, d in self.min_distance_per_link_m.items()})
        row.update(
            {
                "time_in_pdd_s": self.time_in_pdd_s,
                "psd_breaches": self.psd_breaches,
                "time_warn_s": self.time_warn_s,
                "warn_onsets": self.warn_onsets,
                "time_stop_s": self.time_stop_s,
                "stop_onsets": self.stop_onsets,
                "missing_data_s": self.missing_data_s,
            }
        )
        return row


class EventRow(TypedDict):
    """One row of the audit's events table: an episode (as in a replay's ``events.csv``) of one
    recording under one parameter set; times in s, the smallest distance in m (None: none)."""

    recording: str
    parameter_set: str
    method: Method
    kind: EventKind
    t_start_s: float
    t_end_s: float
    duration_s: float
    body: str
    link: str
    min_distance_m: float | None
    reason: str
    reason_kind: ReasonKind


def table_rows(result: AuditResult) -> list[AuditRow]:
    """The rows of the audit table (see the module docstring), in recording, parameter set,
    method order."""
    swept = list(dict.fromkeys(k for p in result.parameter_sets for k, _ in p.changes))
    links = list(
        dict.fromkeys(link for p in result.prepared.values() for _, names in p.names.values() for link in names)
    )
    rows = []
    for d in result.decided:
        prepared = result.prepared[d.recording]
        changes = dict(d.parameter_set.changes)
        for method, m in d.metrics.items():
            per_link = m.min_distance_per_link_m
            per_body = m.min_distance_per_body_m
            nearest_link = min(per_link, key=lambda link: per_link[link]) if per_link else ""
            nearest_body = min(per_body, key=lambda body: per_body[body], default="")
            finite = math.isfinite(m.min_distance_m)
            rows.append(
                AuditRow(
                    recording=d.recording,
                    method=method,
                    parameter_set=d.parameter_set.name,
                    swept={key: changes.get(key) for key in swept},
                    samples=m.samples,
                    duration_s=m.samples * prepared.period_s,
                    min_distance_m=_finite(m.min_distance_m),
                    min_distance_link=nearest_link if finite else "",
                    min_distance_body=nearest_body if finite else "",
                    min_distance_per_link_m={link: _finite(per_link.get(link, math.inf)) for link in links},
                    time_in_pdd_s=m.time_in_pdd_s,
                    psd_breaches=m.psd_breaches,
                    time_warn_s=m.time_warn_s,
                    warn_onsets=m.warn_onsets,
                    time_stop_s=m.time_stop_s,
                    stop_onsets=m.stop_onsets,
                    missing_data_s=m.missing_data_s,
                )
            )
    return rows


def closest_first(rows: list[AuditRow]) -> list[AuditRow]:
    """The whole-arm rows of the configuration as it is (parameter set ``default``) that have a
    closest approach, closest first: the audit's ranking."""
    ranked = [r for r in rows if r.parameter_set == DEFAULT and r.method == "whole_arm"]
    return sorted((r for r in ranked if r.min_distance_m is not None), key=lambda r: r.min_distance_m or 0.0)


def event_rows(result: AuditResult) -> list[EventRow]:
    """Every episode of every recording x parameter set x method."""
    rows: list[EventRow] = []
    for d in result.decided:
        for method, episodes in d.episodes.items():
            rows += [
                {
                    "recording": d.recording,
                    "parameter_set": d.parameter_set.name,
                    "method": method,
                    "kind": e.kind,
                    "t_start_s": e.t_start_s,
                    "t_end_s": e.t_end_s,
                    "duration_s": e.t_end_s - e.t_start_s,
                    "body": e.body,
                    "link": e.link,
                    "min_distance_m": None if math.isnan(e.min_distance_m) else e.min_distance_m,
                    "reason": e.reason.text,
                    "reason_kind": e.reason.kind,
                }
                for e in episodes
            ]
    return rows


_EVENT_SCHEMA = pa.schema(
    [
        ("recording", pa.string()),
        ("parameter_set", pa.string()),
        ("method", pa.string()),
        ("kind", pa.string()),
        ("t_start_s", pa.float64()),
        ("t_end_s", pa.float64()),
        ("duration_s", pa.float64()),
        ("body", pa.string()),
        ("link", pa.string()),
        ("min_distance_m", pa.float64()),
        ("reason", pa.string()),
        ("reason_kind", pa.string()),
    ]
)


def write_tables(result: AuditResult, out_dir: Path) -> dict[str, Path]:
    """Write ``audit.parquet``, ``audit.csv``, ``events.parquet``, ``events.csv`` and
    ``failures.csv``; returns their paths by name."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [r.columns() for r in table_rows(result)]
    table = pa.Table.from_pylist(rows) if rows else pa.table({"recording": pa.array([], pa.string())})
    events = pa.Table.from_pylist(event_rows(result), schema=_EVENT_SCHEMA)
    paths = {}
    for name, t in ((TABLE, table), (EVENTS, events)):
        pq.write_table(t, out_dir / f"{name}.parquet")
        pa_csv.write_csv(t, out_dir / f"{name}.csv")
        paths[f"{name}.parquet"], paths[f"{name}.csv"] = out_dir / f"{name}.parquet", out_dir / f"{name}.csv"
    with open(out_dir / FAILURES, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["recording", "error"])
        writer.writerows([failure.recording, failure.error] for failure in result.failures)
    paths[FAILURES] = out_dir / FAILURES
    return paths
