"""The audit's report: ``report.html`` with PNG figures (matplotlib, no display needed).

- the recordings ranked by closest approach (whole arm, the configuration as it is), with the
  link and body part it happened on;
- whole-arm against TCP-only side by side: closest approach, PSD breaches, time in WARN and STOP;
- for a sweep, the trade-off of every parameter set: time in WARN against PSD breaches, summed
  over the recordings (whole arm and TCP-only);
- the recordings that could not be audited, with the reason.

The page refers to its figures by relative path: keep the folder together.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

from coboguider.offline.audit.run import AuditResult
from coboguider.offline.audit.sweep import DEFAULT
from coboguider.offline.audit.table import AuditRow, closest_first, table_rows, write_tables
from coboguider.offline.report.figures import save_figure, subplots

REPORT = "report.html"
RANKING_PNG, METHODS_PNG, SWEEP_PNG = "closest_approach.png", "whole_arm_vs_tcp.png", "sweep_tradeoff.png"
MAX_RANKED = 40
"""Recordings shown in the ranking figure (the table lists all)."""


def write_outputs(result: AuditResult, out_dir, psd_m: float) -> dict[str, Path]:
    """The tables (:func:`~coboguider.offline.audit.table.write_tables`) and the report; returns the
    paths written by name. ``psd_m``: the configuration's PSD, m, drawn in the figures."""
    out = Path(out_dir)
    paths = write_tables(result, out)
    rows = table_rows(result)
    whole = closest_first(rows)
    tcp = {r.recording: r for r in rows if r.parameter_set == DEFAULT and r.method == "tcp_only"}
    figures = []
    if whole:
        _ranking_figure(whole[:MAX_RANKED], psd_m, out / RANKING_PNG)
        _methods_figure(whole[:MAX_RANKED], tcp, psd_m, out / METHODS_PNG)
        figures += [RANKING_PNG, METHODS_PNG]
    if len(result.parameter_sets) > 1 and rows:
        _sweep_figure(rows, [p.name for p in result.parameter_sets], out / SWEEP_PNG)
        figures.append(SWEEP_PNG)
    (out / REPORT).write_text(_page(result, whole, tcp, rows, figures))
    paths[REPORT] = out / REPORT
    paths.update({name: out / name for name in figures})
    return paths


def _ranking_figure(ranked: list[AuditRow], psd_m: float, path: Path) -> None:
    fig, ax = subplots(figsize_in=(9.0, 1.5 + 0.3 * len(ranked)))
    labels = [f"{r.recording} ({r.min_distance_link})" for r in ranked]
    values = [math.nan if r.min_distance_m is None else r.min_distance_m for r in ranked]
    ax.barh(range(len(ranked)), values, color=["#c0392b" if v < psd_m else "#2e86c1" for v in values])
    ax.axvline(psd_m, color="k", linestyle="--", label=f"PSD {psd_m:.2f} m")
    ax.set_yticks(range(len(ranked)), labels)
    ax.invert_yaxis()
    ax.set_xlabel("closest approach, whole arm, m")
    ax.set_title("recordings ranked by closest approach (nearest link)")
    ax.legend(loc="lower right")
    save_figure(fig, path)


def _methods_figure(ranked: list[AuditRow], tcp: dict[str, AuditRow], psd_m: float, path: Path) -> None:
    fig, (near, breaches) = subplots(1, 2, figsize_in=(11.0, 1.5 + 0.3 * len(ranked)), sharey=True)
    y = range(len(ranked))
    names = [r.recording for r in ranked]
    tcp_near = [
        tcp[n].min_distance_m if n in tcp and tcp[n].min_distance_m is not None else float("nan") for n in names
    ]
    near.barh([i - 0.2 for i in y], [r.min_distance_m for r in ranked], height=0.4, label="whole arm")
    near.barh([i + 0.2 for i in y], tcp_near, height=0.4, label="TCP only (paper)")
    near.axvline(psd_m, color="k", linestyle="--")
    near.set_yticks(list(y), names)
    near.invert_yaxis()
    near.set_xlabel("closest approach, m")
    near.legend(loc="lower right")
    breaches.barh([i - 0.2 for i in y], [r.psd_breaches for r in ranked], height=0.4, label="whole arm")
    breaches.barh(
        [i + 0.2 for i in y],
        [tcp[n].psd_breaches if n in tcp else 0 for n in names],
        height=0.4,
        label="TCP only (paper)",
    )
    breaches.set_xlabel("PSD breaches")
    fig.suptitle("whole arm vs TCP only, same recordings")
    save_figure(fig, path)


def _sweep_totals(rows: list[AuditRow], names: list[str], method: str) -> list[tuple[str, float, int]]:
    """Per parameter set: (name, WARN time summed over recordings s, PSD breaches summed)."""
    out = []
    for name in names:
        mine = [r for r in rows if r.parameter_set == name and r.method == method]
        out.append((name, sum(r.time_warn_s for r in mine), sum(r.psd_breaches for r in mine)))
    return out


def _sweep_figure(rows: list[AuditRow], names: list[str], path: Path) -> None:
    fig, ax = subplots(figsize_in=(9.0, 6.0))
    for method, marker in (("whole_arm", "o"), ("tcp_only", "s")):
        totals = _sweep_totals(rows, names, method)
        ax.scatter(
            [t[1] for t in totals],
            [t[2] for t in totals],
            marker=marker,
            label="whole arm" if method == "whole_arm" else "TCP only (paper)",
        )
        if method == "whole_arm":
            for name, x, y in totals:
                ax.annotate(name, (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("time in WARN, all recordings, s")
    ax.set_ylabel("PSD breaches, all recordings")
    ax.set_title("warning time vs breaches per parameter set")
    ax.legend()
    save_figure(fig, path)


def _cell(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    return html.escape(str(value))


def _table(header: list[str], rows: list[list[object]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _page(
    result: AuditResult, whole: list[AuditRow], tcp: dict[str, AuditRow], rows: list[AuditRow], figures: list[str]
) -> str:
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>CoboGuider audit</title><style>"
        "body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #ccc;"
        "padding:2px 6px;text-align:right}th{background:#eee}</style></head><body>",
        "<h1>CoboGuider audit</h1>",
        f"<p>{len(result.prepared)} recordings read, {len(result.failures)} failed, "
        f"{len(result.parameter_sets)} parameter set(s). CoboGuider is a warning layer on top of the robot's "
        "certified safety functions, not one of them.</p>",
        "<h2>Closest approach (whole arm)</h2>",
    ]
    if RANKING_PNG in figures:
        parts.append(f"<img src='{RANKING_PNG}' alt='recordings ranked by closest approach'>")
    parts.append(
        _table(
            ["recording", "closest, m", "link", "body", "PSD breaches", "WARN s", "STOP s", "missing s"],
            [
                [
                    r.recording,
                    r.min_distance_m,
                    r.min_distance_link,
                    r.min_distance_body,
                    r.psd_breaches,
                    r.time_warn_s,
                    r.time_stop_s,
                    r.missing_data_s,
                ]
                for r in whole
            ],
        )
    )
    parts.append("<h2>Whole arm vs TCP only</h2>")
    if METHODS_PNG in figures:
        parts.append(f"<img src='{METHODS_PNG}' alt='whole arm vs TCP only'>")
    parts.append(
        _table(
            [
                "recording",
                "closest whole arm, m",
                "closest TCP, m",
                "breaches whole arm",
                "breaches TCP",
                "WARN s whole arm",
                "WARN s TCP",
            ],
            [
                [
                    r.recording,
                    r.min_distance_m,
                    None if (t := tcp.get(r.recording)) is None else t.min_distance_m,
                    r.psd_breaches,
                    None if t is None else t.psd_breaches,
                    r.time_warn_s,
                    None if t is None else t.time_warn_s,
                ]
                for r in whole
            ],
        )
    )
    if SWEEP_PNG in figures:
        names = [p.name for p in result.parameter_sets]
        parts += ["<h2>Sweep: warning time vs breaches</h2>", f"<img src='{SWEEP_PNG}' alt='sweep trade-off'>"]
        totals = zip(_sweep_totals(rows, names, "whole_arm"), _sweep_totals(rows, names, "tcp_only"))
        parts.append(
            _table(
                ["parameter set", "WARN s whole arm", "breaches whole arm", "WARN s TCP", "breaches TCP"],
                [[w[0], w[1], w[2], t[1], t[2]] for w, t in totals],
            )
        )
    if result.failures:
        parts.append("<h2>Failed recordings</h2>")
        parts.append(_table(["recording", "error"], [[f.recording, f.error] for f in result.failures]))
    parts.append("</body></html>\n")
    return "\n".join(parts)
