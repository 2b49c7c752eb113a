"""The paper's collaborative-assembly study (sec. V) as a repeatable analysis.

A study is a set of recording folders, each labelled by a ``session.json``
(``{"participant": "P1", "condition": "V"}``; see ``docs/study.md``). :func:`analyze`
replays every recording through the whole-arm monitor and the paper's TCP-only baseline
(:func:`coboguider.replay.replay`, or its ``summary.json`` when that was made from the same
files with the same parameters), then compares the two feedback conditions, V (visual only)
and VH (visual + haptic), on time inside the potentially dangerous distance (PDD) and on
minimum distance:

- the paper's one-way ANOVA over the participant means (``scipy.stats.f_oneway``): F(1, 8)
  for 5 participants x 2 conditions, the numbers the paper reports;
- the repeated-measures ANOVA the within-subject design calls for
  (``statsmodels.stats.anova.AnovaRM``): F(1, 4);
- a paired t-test (``scipy.stats.ttest_rel``) and Cohen's d_z (mean paired difference over
  its sample SD);
- the change VH vs V as a ratio and as a percentage, separately (the paper's "407 %" is a
  ratio of 4.07, i.e. a 75 % reduction).

:func:`write_outputs` writes ``results.csv`` (one row per recording), ``statistics.json``,
``report.txt`` and the figures (like the paper's figs. 8-10). :func:`generate_study` makes a
study from the simulated cell (:mod:`coboguider.sim`). Units: SI (m, s).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import logging
import math
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coboguider.config import CellConfig, ConfigError, load_config
from coboguider.errors import UsageError
from coboguider.recording import ASSESSMENT_FILE, BODIES_FILE as BODIES_CSV, ROBOT_FILE as ROBOT_CSV
from coboguider.recording import SESSION_FILE as SESSION_JSON, Session, read_session, write_session
from coboguider.recording.session import LABELS
from coboguider.io.traces import TraceError
from coboguider.io.json_files import file_sha256, jsonable, write_json
from coboguider.replay import on_time_base, open_inputs, replay
from coboguider.style import line_style, use_matplotlib_style

log = logging.getLogger(__name__)

CONDITIONS = ("V", "VH")
"""Study conditions: V = visual feedback only (the reference), VH = visual + haptic."""
FEEDBACK = {"V": "visual", "VH": "haptic"}
"""Simulated feedback (:class:`coboguider.sim.SimConfig`) per condition."""
METHODS = ("whole_arm", "tcp_only")
"""Monitoring methods reported side by side (``summary.json`` ``metrics`` keys)."""
TESTED = ("time_in_pdd_s", "min_distance_m")
"""Metrics compared between conditions with the statistical tests."""
DESCRIBED = ("time_in_pdd_s", "min_distance_m", "psd_breaches", "time_warn_s", "time_stop_s", "missing_data_s")
"""Per-recording metrics in ``results.csv`` and in the per-condition description."""
SUMMARY_JSON = "summary.json"
REPLAY_SUBDIR = "replay"
REPLAY_OPTIONS = {"retime": "recorded", "rate_hz": None, "skip_bad_rows": False}
"""Replay options of a study (``mocap_frame`` comes from ``session.json``)."""


class StudyError(UsageError):
    """Unusable study input; the message says which recording and what is missing."""


# --------------------------------------------------------------------------- recordings


def read_labels(recording: Path) -> Session:
    """Read ``recording/session.json`` (:func:`coboguider.recording.read_session`) and check it
    labels a study recording: a participant and a known condition; :class:`StudyError` saying
    what is wrong."""
    path = Path(recording) / SESSION_JSON
    if not path.is_file():
        raise StudyError(f"{recording}: no {SESSION_JSON} (it must give the participant and the condition, "
                         f'e.g. {{"participant": "P1", "condition": "V"}})')
    try:
        session = read_session(recording)
    except UsageError as exc:
        raise StudyError(str(exc)) from None
    for key in LABELS:
        if not getattr(session, key):
            raise StudyError(f"{path}: no {key!r} (expected e.g. "
                             f'{{"participant": "P1", "condition": "V"}})')
    if session.condition not in CONDITIONS:
        raise StudyError(f"{path}: unknown condition {session.condition!r} (known: {', '.join(CONDITIONS)})")
    return session


def summary_mismatch(summary: dict, recording: Path, config: CellConfig, session: Session) -> str | None:
    """Why an existing ``summary.json`` cannot stand for a replay with ``config``, or None.

    It stands when its parameters equal ``config`` (as JSON), its options are the study's
    (:data:`REPLAY_OPTIONS`, ``mocap_frame`` from the session) and the SHA-256 of the
    recording's ``robot.csv`` and ``bodies.csv`` are the ones it was made from.
    """
    expected = json.loads(json.dumps(jsonable(dataclasses.asdict(config))))
    params = summary.get("parameters")
    if params != expected:
        if not isinstance(params, dict):
            return "it has no parameters"
        keys = sorted(k for k in set(params) | set(expected) if params.get(k) != expected.get(k))
        return f"it was made with other parameters ({', '.join(keys)})"
    options = summary.get("options", {})
    wanted = dict(REPLAY_OPTIONS, mocap_frame=session.mocap_frame)
    for key, value in wanted.items():
        if options.get(key) != value:
            return f"it was made with option {key}={options.get(key)!r}, the study uses {value!r}"
    inputs = summary.get("inputs", {})
    files = [("robot", inputs.get("robot", {}), ROBOT_CSV)] + [
        (name, info, BODIES_CSV) for name, info in inputs.get("bodies", {}).items()]
    for name, info, filename in files:
        path = recording / filename
        if info.get("file") != filename or not path.is_file() or info.get("sha256") != file_sha256(path):
            return f"the {name} input changed since (or is not {filename})"
    if "metrics" not in summary or not all(m in summary["metrics"] for m in METHODS):
        return "it has no metrics of both methods"
    return None


@dataclass(frozen=True)
class RecordingResult:
    """One analysed recording.

    Attributes:
        path: the recording folder.
        session: its labels.
        source: ``"summary.json"`` (reused) or ``"replayed"``.
        replay_dir: where its ``summary.json`` (and the replay's other outputs) are.
        duration_s: span of the monitor's time base, s.
        metrics: ``summary.json`` metrics per method (``whole_arm``, ``tcp_only``).
    """

    path: Path
    session: Session
    source: str
    replay_dir: Path
    duration_s: float
    metrics: Mapping[str, Mapping[str, object]]

    def value(self, method: str, metric: str) -> float:
        """A metric as a float (a missing minimum distance, no valid sample, is NaN)."""
        v = self.metrics[method][metric]
        return math.nan if v is None else float(v)


def replay_dir(recording: Path) -> Path:
    """Where the replay outputs of a recording go: the folder itself, unless it holds an
    ``assessment.csv`` with no ``summary.json`` beside it (the live monitor's own log, which a
    replay must not replace): then its ``replay/`` subfolder."""
    recording = Path(recording)
    if (recording / ASSESSMENT_FILE).exists() and not (recording / SUMMARY_JSON).exists():
        return recording / REPLAY_SUBDIR
    return recording


def analyze_recording(recording: Path, config: CellConfig, *, force_replay: bool = False) -> RecordingResult:
    """Replay one recording (or reuse its matching ``summary.json``); outputs go to :func:`replay_dir`."""
    recording = Path(recording)
    if not recording.is_dir():
        raise StudyError(f"{recording}: not a recording folder")
    session = read_labels(recording)
    for name in (ROBOT_CSV, BODIES_CSV):
        if not (recording / name).is_file():
            raise StudyError(f"{recording}: no {name}")
    summary, source = None, "summary.json"
    out = replay_dir(recording)
    summary_path = out / SUMMARY_JSON
    if summary_path.is_file() and not force_replay:
        try:
            summary = json.loads(summary_path.read_text())
            why = summary_mismatch(summary, recording, config, session)
        except (json.JSONDecodeError, AttributeError, TypeError) as exc:
            why = f"it is not a replay summary ({exc})"
        if why is not None:
            log.info("%s: replaying again: %s %s", recording, summary_path, why)
            summary = None
    if summary is None:
        source = "replayed"
        try:
            summary = replay(recording / ROBOT_CSV, recording / BODIES_CSV, config, out,
                             mocap_frame=session.mocap_frame, **REPLAY_OPTIONS)
        except (TraceError, ValueError) as exc:
            raise StudyError(f"{recording}: cannot replay: {exc}") from None
    tb = summary["time_base"]
    result = RecordingResult(recording, session, source, out, float(tb["t_end_s"] - tb["t_start_s"]), summary["metrics"])
    if result.metrics["whole_arm"]["valid_samples"] == 0:
        raise StudyError(f"{recording}: no valid sample (every sample is missing data): nothing to analyse")
    return result


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class Change:
    """Change from the reference condition V to VH.

    Attributes:
        reference, other: the two means (V, VH).
        ratio: ``other / reference`` (VH / V).
        inverse_ratio: ``reference / other`` (V / VH; the paper's "407 %" is this, 4.07).
        percent: ``100 (other - reference) / reference``, % (negative: a reduction).
    """

    reference: float
    other: float
    ratio: float
    inverse_ratio: float
    percent: float


def change(reference: float, other: float) -> Change:
    """Ratio and percentage change from ``reference`` to ``other`` (NaN where undefined)."""
    ratio = other / reference if reference != 0 else math.nan
    inverse = reference / other if other != 0 else math.nan
    return Change(reference, other, ratio, inverse, 100.0 * (ratio - 1.0))


def format_change(c: Change, unit: str = "", digits: int = 2) -> str:
    """E.g. ``22.69 s -> 5.57 s: VH/V = 0.245 (V/VH = 4.07), change -75.5 %``."""
    u = f" {unit}" if unit else ""
    return (f"{c.reference:.{digits}f}{u} -> {c.other:.{digits}f}{u}: VH/V = {c.ratio:.3g} "
            f"(V/VH = {c.inverse_ratio:.3g}), change {c.percent:+.1f} %")


def cell_means(results: Sequence[RecordingResult], method: str, metric: str) -> dict[str, dict[str, float]]:
    """participant -> condition -> mean of the metric over that participant's recordings."""
    values: dict[str, dict[str, list[float]]] = {}
    for r in results:
        values.setdefault(r.session.participant, {}).setdefault(r.session.condition, []).append(r.value(method, metric))
    return {p: {c: float(np.mean(v)) for c, v in by.items()} for p, by in values.items()}


def incomplete_participants(cells: Mapping[str, Mapping[str, float]]) -> list[str]:
    """Messages for the participants that lack a condition (sorted)."""
    return [f"participant {p} has no {', '.join(c for c in CONDITIONS if c not in by)} recording"
            for p, by in sorted(cells.items()) if any(c not in by for c in CONDITIONS)]


def compare(cells: Mapping[str, Mapping[str, float]]) -> dict:
    """Descriptives and tests of V vs VH over participant cell means.

    Args:
        cells: participant -> condition -> value (one value per participant and condition).

    Returns:
        ``per_condition`` (n, mean, sd, min, max), ``change`` (:class:`Change` as a dict),
        ``oneway_anova`` (the paper's test: F, df_between, df_within, p), and, when every
        participant has both conditions, ``rm_anova`` (F, df_num, df_den, p), ``paired_t``
        (t, df, p), ``cohens_dz``, ``mean_difference`` (VH - V); otherwise ``within_subject``
        gives the reason they were not computed.
    """
    from scipy import stats

    groups = {c: np.array([by[c] for _, by in sorted(cells.items()) if c in by]) for c in CONDITIONS}
    out: dict = {"per_condition": {c: _describe(v) for c, v in groups.items()}}
    out["change"] = dataclasses.asdict(change(float(np.mean(groups["V"])), float(np.mean(groups["VH"]))))
    if min(len(v) for v in groups.values()) < 2:
        out["oneway_anova"] = {"error": "needs at least 2 participants per condition"}
    else:
        f, p = stats.f_oneway(groups["V"], groups["VH"])
        n = sum(len(v) for v in groups.values())
        out["oneway_anova"] = {"F": float(f), "df_between": 1, "df_within": n - 2, "p": float(p),
                               "library": "scipy.stats.f_oneway"}
    missing = incomplete_participants(cells)
    if missing:
        out["within_subject"] = {"error": "; ".join(missing) + ": the repeated-measures ANOVA and the paired "
                                 "t-test need every participant in both conditions"}
        return out
    if len(cells) < 2:
        out["within_subject"] = {"error": "needs at least 2 participants"}
        return out
    v, vh = groups["V"], groups["VH"]
    out.update(rm_anova(cells))
    t, p = stats.ttest_rel(vh, v)
    diff = vh - v
    sd = float(np.std(diff, ddof=1))
    out["paired_t"] = {"t": float(t), "df": len(diff) - 1, "p": float(p), "library": "scipy.stats.ttest_rel"}
    out["mean_difference"] = float(np.mean(diff))
    out["cohens_dz"] = float(np.mean(diff)) / sd if sd > 0 else math.nan
    return out


def rm_anova(cells: Mapping[str, Mapping[str, float]]) -> dict:
    """One-factor repeated-measures ANOVA (statsmodels ``AnovaRM``) over complete cells."""
    import pandas as pd
    from statsmodels.stats.anova import AnovaRM

    frame = pd.DataFrame([{"participant": p, "condition": c, "value": by[c]}
                          for p, by in sorted(cells.items()) for c in CONDITIONS])
    table = AnovaRM(frame, depvar="value", subject="participant", within=["condition"]).fit().anova_table
    row = table.loc["condition"]
    return {"rm_anova": {"F": float(row["F Value"]), "df_num": int(row["Num DF"]), "df_den": int(row["Den DF"]),
                         "p": float(row["Pr > F"]), "library": "statsmodels.stats.anova.AnovaRM"}}


def _describe(values: np.ndarray) -> dict:
    if len(values) == 0:
        return {"n": 0, "mean": math.nan, "sd": math.nan, "min": math.nan, "max": math.nan}
    return {"n": int(len(values)), "mean": float(np.mean(values)),
            "sd": float(np.std(values, ddof=1)) if len(values) > 1 else math.nan,
            "min": float(np.min(values)), "max": float(np.max(values))}


# --------------------------------------------------------------------------- the study


@dataclass(frozen=True)
class StudyResult:
    """Per-recording results and the statistics of a study.

    Attributes:
        recordings: one result per recording, in input order.
        statistics: design and, per ``"<method>.<metric>"``, the output of :func:`compare`
            (tested metrics) or the per-condition description (others).
        config: the configuration the recordings were assessed with.
    """

    recordings: tuple[RecordingResult, ...]
    statistics: dict
    config: CellConfig


def analyze(recordings: Sequence[str | Path], config: CellConfig, *, force_replay: bool = False) -> StudyResult:
    """Analyse a study: replay (or reuse) every recording, then compare V and VH.

    Raises:
        StudyError: no recordings, a recording without ``session.json``, participant or
            condition, an unknown condition, missing or empty traces, or a condition with
            no recording at all. A participant missing one condition is not an error: the
            within-subject tests are then reported as not computed, with the reason.
    """
    if not recordings:
        raise StudyError("no recordings given")
    paths = [Path(r) for r in recordings]
    if len(set(p.resolve() for p in paths)) != len(paths):
        raise StudyError("a recording is given twice")
    results = tuple(analyze_recording(p, config, force_replay=force_replay) for p in paths)
    for c in CONDITIONS:
        if not any(r.session.condition == c for r in results):
            raise StudyError(f"no recording of condition {c} ({FEEDBACK[c]} feedback): nothing to compare with")
    participants = sorted({r.session.participant for r in results})
    cells = cell_means(results, "whole_arm", "time_in_pdd_s")
    stats: dict = {"design": {
        "participants": participants,
        "conditions": list(CONDITIONS),
        "recordings": {c: sum(r.session.condition == c for r in results) for c in CONDITIONS},
        "complete": not incomplete_participants(cells),
        "incomplete": incomplete_participants(cells),
        "pdd_m": config.safety.pdd_m, "psd_m": config.safety.psd_m,
        "cell_value": "mean over a participant's recordings in a condition",
    }}
    for method in METHODS:
        for metric in DESCRIBED:
            cells = cell_means(results, method, metric)
            key = f"{method}.{metric}"
            if metric in TESTED:
                stats[key] = compare(cells)
            else:
                stats[key] = {"per_condition": {c: _describe(np.array([by[c] for by in cells.values() if c in by]))
                                                for c in CONDITIONS}}
    for message in stats["design"]["incomplete"]:
        log.warning("%s: within-subject tests not computed", message)
    return StudyResult(results, stats, config)


def result_rows(result: StudyResult, relative_to: Path | None = None) -> list[dict]:
    """Rows of ``results.csv``: labels, source, duration and the metrics of both methods
    (recording paths relative to ``relative_to`` when given)."""
    rows = []
    for r in result.recordings:
        path = os.path.relpath(r.path, relative_to) if relative_to is not None else str(r.path)
        row = {"recording": path, "participant": r.session.participant, "condition": r.session.condition,
               "source": r.source, "duration_s": r.duration_s}
        for method in METHODS:
            for metric in DESCRIBED:
                row[f"{method}_{metric}"] = r.metrics[method][metric]
        for link, v in r.metrics["whole_arm"]["min_distance_per_link_m"].items():
            row[f"whole_arm_min_distance_{link}_m"] = math.nan if v is None else v
        rows.append(row)
    return rows


def _fmt(x: float, spec: str) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def _p(p: float) -> str:
    return "-" if p is None or not math.isfinite(p) else (f"{p:.4f}" if p >= 1e-3 else f"{p:.2e}")


def format_report(result: StudyResult) -> str:
    """The readable report: design, per recording, per condition, tests."""
    s, d = result.statistics, result.statistics["design"]
    lines = [f"Study: {len(d['participants'])} participants ({', '.join(d['participants'])}), "
             f"recordings V: {d['recordings']['V']}, VH: {d['recordings']['VH']}; "
             f"PDD {d['pdd_m']} m, PSD {d['psd_m']} m"]
    lines += [f"warning: {m}" for m in d["incomplete"]]
    lines.append("")
    lines.append(f"{'recording':28s} {'part.':6s} {'cond':4s} {'dur s':>6s} | {'whole arm':^27s} | {'TCP only':^27s}")
    lines.append(f"{'':28s} {'':6s} {'':4s} {'':6s} | {'PDD s':>6s} {'min m':>6s} {'PSD#':>4s} {'WARN s':>7s}"
                 f" | {'PDD s':>6s} {'min m':>6s} {'PSD#':>4s} {'WARN s':>7s}")
    for r in result.recordings:
        cells = []
        for m in METHODS:
            cells.append(f"{_fmt(r.value(m, 'time_in_pdd_s'), '6.2f')} {_fmt(r.value(m, 'min_distance_m'), '6.3f')} "
                         f"{int(r.value(m, 'psd_breaches')):4d} {_fmt(r.value(m, 'time_warn_s'), '7.2f')}")
        lines.append(f"{r.path.name[:28]:28s} {r.session.participant[:6]:6s} {r.session.condition:4s} "
                     f"{r.duration_s:6.2f} | {cells[0]} | {cells[1]}")
    labels = {"time_in_pdd_s": ("time inside PDD", "s", 2), "min_distance_m": ("minimum distance", "m", 4)}
    for method in METHODS:
        lines += ["", f"== {method.replace('_', ' ')} =="]
        for metric in ("psd_breaches", "time_warn_s"):
            pc = s[f"{method}.{metric}"]["per_condition"]
            lines.append(f"{metric}: mean V {_fmt(pc['V']['mean'], '.2f')}, VH {_fmt(pc['VH']['mean'], '.2f')}")
        for metric in TESTED:
            name, unit, digits = labels[metric]
            st = s[f"{method}.{metric}"]
            pc = st["per_condition"]
            lines.append(f"{name}: V {_fmt(pc['V']['mean'], f'.{digits}f')} +- {_fmt(pc['V']['sd'], f'.{digits}f')} {unit}"
                         f" (n={pc['V']['n']}), VH {_fmt(pc['VH']['mean'], f'.{digits}f')} +- "
                         f"{_fmt(pc['VH']['sd'], f'.{digits}f')} {unit} (n={pc['VH']['n']})")
            lines.append("  " + format_change(Change(**st["change"]), unit, digits))
            ow = st["oneway_anova"]
            lines.append("  one-way ANOVA (the paper's): " + (ow["error"] if "error" in ow else
                         f"F({ow['df_between']},{ow['df_within']}) = {ow['F']:.4f}, p = {_p(ow['p'])}"))
            if "within_subject" in st:
                lines.append(f"  within-subject tests not computed: {st['within_subject']['error']}")
                continue
            rm, pt = st["rm_anova"], st["paired_t"]
            lines.append(f"  repeated-measures ANOVA: F({rm['df_num']},{rm['df_den']}) = {_fmt(rm['F'], '.4f')}, "
                         f"p = {_p(rm['p'])}")
            lines.append(f"  paired t-test: t({pt['df']}) = {_fmt(pt['t'], '.4f')}, p = {_p(pt['p'])}; "
                         f"Cohen's d_z = {_fmt(st['cohens_dz'], '.3f')} (VH - V = {_fmt(st['mean_difference'], '.4f')} {unit})")
    return "\n".join(lines)


def write_outputs(result: StudyResult, study_dir: str | Path, *, plots: bool = True) -> list[Path]:
    """Write ``results.csv`` (recording paths relative to ``study_dir``), ``statistics.json``,
    ``report.txt`` and the PNG figures; returns the paths written."""
    out = Path(study_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = result_rows(result, out)
    fields = list(dict.fromkeys(k for row in rows for k in row))
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fields, lineterminator="\n", restval="")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if v is None or isinstance(v, float) and math.isnan(v) else
                                 repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    write_json(out / "statistics.json", result.statistics, indent=1)
    (out / "report.txt").write_text(format_report(result) + "\n")
    written = [out / "results.csv", out / "statistics.json", out / "report.txt"]
    if plots:
        written += plot_study(result, out)
    return written


# --------------------------------------------------------------------------- distances over time


def distance_traces(recording: Path, config: CellConfig, mocap_frame: bool = False
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest distance body <-> robot over time, both methods, on the replay's time base.

    Returns:
        (t_s, whole_arm_m, tcp_only_m), shape (T,) each; NaN where data is missing.
    """
    from coboguider.kinematics.distances import TcpQuery, WholeArmQuery

    recording = Path(recording)
    robot, bodies = open_inputs(recording / ROBOT_CSV, recording / BODIES_CSV)
    radii = tuple(b.radius_m for b in config.bodies)
    queries = (WholeArmQuery(config.robot, radii), TcpQuery(config.robot, radii))
    t, out = [], ([], [])
    for c in on_time_base(robot, bodies, config, mocap_frame=mocap_frame):
        missing = np.array([m is not None for m in c.missing])
        t.append(c.t)
        for query, d in zip(queries, out):
            d.append(np.where(missing, np.nan, query.compute_batch(c.q, c.qd, c.centres).distance.min(axis=1)))
    t, out = np.concatenate(t), [np.concatenate(d) for d in out]
    return t, out[0], out[1]


# --------------------------------------------------------------------------- figures


def plot_study(result: StudyResult, out_dir: Path) -> list[Path]:
    """Figures like the paper's: ``distance_V.png`` and ``distance_VH.png`` (figs. 9-10, see
    :func:`distance_figure`) and ``conditions.png`` (fig. 8, see :func:`conditions_figure`)."""
    import matplotlib.pyplot as plt

    figures = [(f"distance_{c}.png", distance_figure(result, c)) for c in CONDITIONS]
    figures.append(("conditions.png", conditions_figure(result)))
    written = []
    for name, fig in figures:
        fig.savefig(out_dir / name)
        plt.close(fig)
        written.append(out_dir / name)
    return written


def distance_figure(result: StudyResult, condition: str):
    """Distance hand - robot (m) over time from each recording's start (s) of every recording of
    ``condition``, whole arm (top) and TCP only (bottom), with the PDD and PSD lines in the shared
    style (:mod:`coboguider.style`); the legend outside the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    use_matplotlib_style()
    s = result.config.safety
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for r in (r for r in result.recordings if r.session.condition == condition):
        t, whole, tcp = distance_traces(r.path, result.config, r.session.mocap_frame)
        for ax, d in zip(axes, (whole, tcp)):
            ax.plot(t - t[0], d, lw=0.9, label=r.session.participant)
    for ax, title in zip(axes, ("whole arm (nearest link)", "TCP only (the paper's method)")):
        ax.axhline(s.pdd_m, **line_style("pdd", f"PDD {s.pdd_m:.2f} m"))
        ax.axhline(s.psd_m, **line_style("psd", f"PSD {s.psd_m:.2f} m (stop boundary)"))
        ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
        ax.set_ylabel("distance hand - robot, m")
        ax.set_title(f"{condition} ({FEEDBACK[condition]} feedback): {title}")
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    axes[1].set_xlabel("time from the start of the recording, s")
    return fig


def conditions_figure(result: StudyResult):
    """Time inside the PDD (s) and minimum distance (m) per condition and method: boxes, each
    participant's values joined across conditions, the PSD line on the distance panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    use_matplotlib_style()
    s = result.config.safety
    fig, axes = plt.subplots(2, 2, figsize=(9, 7))
    for row, method in enumerate(METHODS):
        for col, (metric, label) in enumerate((("time_in_pdd_s", "time inside PDD, s"),
                                               ("min_distance_m", "minimum distance, m"))):
            ax, cells = axes[row, col], cell_means(result.recordings, method, metric)
            data = [[by[c] for by in cells.values() if c in by] for c in CONDITIONS]
            ax.boxplot(data, tick_labels=list(CONDITIONS), widths=0.5, showfliers=False)
            for p, by in sorted(cells.items()):
                xs = [k + 1 for k, c in enumerate(CONDITIONS) if c in by]
                ax.plot(xs, [by[CONDITIONS[x - 1]] for x in xs], "o-", color="grey", alpha=0.6, ms=4)
            if metric == "min_distance_m":
                ax.axhline(s.psd_m, **line_style("psd", f"PSD {s.psd_m:.2f} m"))
                ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
            ax.set_ylabel(label)
            ax.set_title(method.replace("_", " "))
    return fig


# --------------------------------------------------------------------------- generation


def participant_seed(seed: int, participant: int) -> int:
    """Simulation seed of participant ``participant`` (1-based): the same in both conditions."""
    return 1000 * seed + participant


def generate_study(out_dir: str | Path, participants: int = 5, seed: int = 0, duration_s: float = 30.0, *,
                   rate_hz: float = 125.0, config: CellConfig | None = None) -> list[Path]:
    """Simulate a study: per participant one V (visual) and one VH (haptic) recording.

    Recordings are ``out_dir/P<i>_<condition>/`` with ``robot.csv``, ``bodies.csv``,
    ``truth.json`` (:func:`coboguider.sim.simulate`) and ``session.json``. A participant is
    the same simulated worker (seed :func:`participant_seed`) in both conditions; only the
    reaction model differs (:data:`coboguider.sim.HAPTIC` vs :data:`coboguider.sim.VISUAL`).

    Raises:
        StudyError: fewer than 1 participant, or a recording folder that already holds a recording.
    """
    from coboguider.sim import SimConfig, simulate

    if participants < 1:
        raise StudyError(f"participants must be at least 1, got {participants}")
    config = config or CellConfig()
    out, paths = Path(out_dir), []
    for i in range(1, participants + 1):
        for condition in CONDITIONS:
            rec = out / f"P{i}_{condition}"
            if (rec / SESSION_JSON).exists() or (rec / "truth.json").exists():
                raise StudyError(f"{rec}: a recording exists already (recordings are never overwritten)")
            sim = SimConfig(duration_s=duration_s, robot_rate_hz=rate_hz, mocap_rate_hz=rate_hz,
                            seed=participant_seed(seed, i), feedback=FEEDBACK[condition])
            simulate(config, sim, rec)
            write_session(rec, Session(f"P{i}", condition, extra={
                "simulated": True, "feedback": FEEDBACK[condition], "sim_seed": sim.seed}))
            paths.append(rec)
    return paths


# --------------------------------------------------------------------------- command line


def add_parser(commands) -> argparse.ArgumentParser:
    """Add ``study analyze`` and ``study generate`` to an ``argparse`` subparsers object
    (``coboguider study ...``); each sets ``func`` to :func:`main_analyze` / :func:`main_generate`."""
    study = commands.add_parser("study", help="the V vs VH collaborative-assembly study (paper sec. V)")
    add_subcommands(study.add_subparsers(dest="study_command", required=True))
    return study


def add_subcommands(sub) -> None:
    """Add ``analyze`` and ``generate`` to a subparsers object."""
    an = sub.add_parser("analyze", help="replay and compare recordings labelled by session.json")
    an.add_argument("recordings", nargs="+", help="recording folders (robot.csv, bodies.csv, session.json)")
    an.add_argument("--config", help="cell configuration TOML (default: embedded defaults)")
    an.add_argument("--out", default="study", help="output folder (results.csv, statistics.json, report, PNGs)")
    an.add_argument("--force-replay", action="store_true", help="replay even where summary.json matches")
    an.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    an.set_defaults(func=main_analyze)
    gen = sub.add_parser("generate", help="simulate a study (one V and one VH recording per participant)")
    gen.add_argument("--out", required=True, help="study folder to create")
    gen.add_argument("--participants", type=int, default=5)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--duration", type=float, default=30.0, help="simulated time per recording, s")
    gen.add_argument("--rate", type=float, default=125.0, help="robot and mocap sample rate, Hz")
    gen.add_argument("--config", help="cell configuration TOML (default: embedded defaults)")
    gen.set_defaults(func=main_generate)


def main_analyze(args: argparse.Namespace) -> int:
    """``coboguider study analyze``: print the report, write the outputs."""
    result = analyze(args.recordings, load_config(args.config), force_replay=args.force_replay)
    written = write_outputs(result, args.out, plots=not args.no_plots)
    print(format_report(result))
    print(f"\noutputs in {args.out}: {', '.join(p.name for p in written)}")
    return 0


def main_generate(args: argparse.Namespace) -> int:
    """``coboguider study generate``: simulate the recordings."""
    paths = generate_study(args.out, args.participants, args.seed, args.duration, rate_hz=args.rate,
                           config=load_config(args.config))
    print(f"{len(paths)} recordings in {args.out}: {', '.join(p.name for p in paths)}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m coboguider.study analyze|generate ...`` (same as ``coboguider study``)."""
    parser = argparse.ArgumentParser(prog="python -m coboguider.study", description=__doc__.split("\n\n")[0])
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ConfigError, StudyError, OSError) as exc:
        print(f"coboguider: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
