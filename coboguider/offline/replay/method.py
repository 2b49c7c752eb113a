"""One method (whole-arm or TCP-only) over a recording, in two stages.

:class:`MethodGeometry` computes the pair distances and approach speeds, which depend on no
safety parameter but ``k_r``, ``k_h``; :class:`MethodRun` takes the live monitor's decision over
that geometry (:func:`~coboguider.monitor.decide`, :class:`~coboguider.monitor.LevelFilter`)
block by block and keeps the levels' episodes and the recording's metrics. ``coboguider audit``
keeps the first stage and runs the second for many parameter sets.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np

from coboguider.config import CellConfig
from coboguider.core.reasons import CLEAR, Reason
from coboguider.core.state import Level
from coboguider.kinematics.distances import WholeArmQuery, distance_query
from coboguider.monitor import LevelFilter, PairApproach, PairDecision, cue_intensity, decide, pair_approach
from coboguider.monitor.decision import pair_reaction_times, ratio_exact_below, screen_pairs
from coboguider.offline.replay.inputs import GridChunk

log = logging.getLogger(__name__)

EventKind = Literal["WARN", "STOP", "PSD_BREACH", "MISSING_DATA"]
"""What an episode is of (the ``kind`` of ``events.csv``): the level WARN, the level STOP, a body
inside a PSD, missing data."""
EVENT_KINDS: tuple[EventKind, ...] = get_args(EventKind)
"""Every episode kind, in the order episodes starting at one time are listed."""


@dataclass
class Episode:
    """A contiguous interval where some condition held (one row of ``events.csv``)."""

    kind: EventKind
    t_start_s: float
    t_end_s: float
    body: str = ""
    link: str = ""
    min_distance_m: float = math.nan
    reason: Reason = CLEAR
    """Why: the missing data's reason, else the level's reason at the episode's start."""


@dataclass
class MethodMetrics:
    """Recording metrics of one method (whole-arm or TCP-only). Times in s, distances in m."""

    samples: int = 0
    valid_samples: int = 0
    time_in_pdd_s: float = 0.0
    time_warn_s: float = 0.0
    time_stop_s: float = 0.0
    missing_data_s: float = 0.0
    psd_breaches: int = 0
    warn_onsets: int = 0
    stop_onsets: int = 0
    min_distance_m: float = math.inf
    min_distance_per_link_m: dict[str, float] = field(default_factory=dict)
    min_distance_per_body_m: dict[str, float] = field(default_factory=dict)


@dataclass
class BlockGeometry:
    """The geometry stage's result for one method over a block of samples: what its decision
    needs, computed once and independent of the safety parameters except ``k_r`` and ``k_h``
    (which weight ``V_a``). Pairs are flattened body-major, as in
    :class:`~coboguider.kinematics.distances.PairGeometry`.

    Attributes:
        t: step times, s, (T,).
        missing: per step, None or why its data is missing (the monitor STOPs there).
        distance: signed distance of every pair, m, (T, n_pairs).
        approach: ``V_a`` and the speeds towards each other (ISO inputs) of every pair, m/s.
        direction: unit vector link witness point -> body of every pair, base frame, (T, n_pairs, 3);
            None when not kept (only the per-sample log uses it).
        top_speeds: the largest speed of any point of any link and of any body part, m/s, (T,)
            each: the decision screens the pairs with them as the live monitor does
            (:func:`~coboguider.monitor.decision.screen_pairs`); None: no screen (TCP-only, or
            ``safety.screen_pairs`` off).
    """

    t: np.ndarray
    missing: list[Reason | None]
    distance: np.ndarray
    approach: PairApproach
    direction: np.ndarray | None = None
    top_speeds: tuple[np.ndarray, np.ndarray] | None = None


class MethodGeometry:
    """The geometry stage of one method (whole-arm or TCP-only): its distance query over the
    monitor's time base, with no safety parameter but ``k_r``, ``k_h``."""

    def __init__(self, config: CellConfig, tcp_only: bool):
        self.query = distance_query(dataclasses.replace(config.robot, tcp_only=tcp_only), config.bodies)
        self.safety = config.safety
        self.body_names = tuple(b.name for b in config.bodies)
        self.link_names = tuple(self.query.link_names)

    def compute(self, c: GridChunk) -> BlockGeometry:
        """The pair geometry of a chunk of the time base."""
        geo = self.query.compute_batch(c.q, c.qd, c.centres, c.rotations)
        v_pair = np.repeat(c.v_body, len(self.link_names), axis=1)
        approach = pair_approach(geo, v_pair, self.safety, iso_speeds=True)
        top_speeds = None
        if self.safety.screen_pairs and isinstance(self.query, WholeArmQuery):
            top_speeds = (
                self.query.link_speed_bound(c.qd).max(axis=1),
                np.sqrt((c.v_body * c.v_body).sum(axis=2).max(axis=1)),
            )
        return BlockGeometry(c.t, c.missing, geo.distance, approach, geo.direction, top_speeds)


@dataclass
class AssessedBlock:
    """A block of samples assessed by :meth:`MethodRun.process`: one entry per sample (T,).

    Attributes:
        level: the level after each sample, int8 :class:`~coboguider.core.state.Level` values.
        reason: the level's reason after each sample.
        body, link: the deciding pair of each sample.
        valid: the sample's input was usable (else the monitor STOPped on missing data).
        decision: the decision over the pairs (margins, deciding pair's distances), m.
        intensity: the bracelet's intensity, [0, 1] (1 at STOP).
        direction: unit vector deciding link -> body, robot base frame, (T, 3).
        distances: signed distance of every pair, m, (T, n_pairs).
        worker_level: each worker's own level after each sample (:attr:`MethodRun.worker_names`
            order), int8 :class:`~coboguider.core.state.Level` values, (T, n_workers).
    """

    level: np.ndarray
    reason: list[Reason]
    body: list[str]
    link: list[str]
    valid: np.ndarray
    decision: PairDecision
    intensity: np.ndarray
    direction: np.ndarray
    distances: np.ndarray
    worker_level: np.ndarray


class MethodRun:
    """The decision stage of one method over the recording, block by block: levels, metrics
    and episodes from the kept :class:`BlockGeometry` and the safety parameters."""

    def __init__(self, config: CellConfig, body_names: tuple[str, ...], link_names: tuple[str, ...]):
        self.config = config
        self.body_names = body_names
        self.link_names = link_names
        self.levels = LevelFilter(config.safety, announce=False)
        self.worker_names = tuple(w.name for w in config.workers)
        n_links = len(link_names)
        self._worker_pairs = [
            np.array([i * n_links + k for i, b in enumerate(config.bodies) if b.worker == w for k in range(n_links)])
            for w in self.worker_names
        ]
        self._worker_filters = [LevelFilter(config.safety, announce=False) for _ in self.worker_names]
        self.metrics = MethodMetrics(
            min_distance_per_link_m={link: math.inf for link in self.link_names},
            min_distance_per_body_m={b: math.inf for b in self.body_names},
        )
        self.episodes: list[Episode] = []
        self._open: dict[EventKind, Episode] = {}
        self._t_r = pair_reaction_times(config, body_names, len(link_names))
        if config.safety.robot_accel_m_s2 > 0.0:
            log.warning(
                "safety.robot_accel_m_s2 = %g m/s^2: replay takes the paper's HPF on the robot's side (it does "
                "not measure the joints' accelerations on its time base): its WARNs may come later than live",
                config.safety.robot_accel_m_s2,
            )

    def _decide(self, g: BlockGeometry) -> tuple[PairDecision, PairApproach]:
        """The decision over the pairs, screened as the live monitor screens them, and the
        approach it was taken on (a screened pair's: its bounds)."""
        safety = self.config.safety
        if g.top_speeds is None:
            return decide(g.distance, g.approach, safety, reaction_time_s=self._t_r), g.approach
        below = ratio_exact_below(self.config.robot.separation_scaling)
        screen = screen_pairs(g.distance, *g.top_speeds, safety, exact_ratio_below=below, reaction_time_s=self._t_r)
        approach = screen.fill(g.approach)
        return decide(g.distance, approach, safety, screen=screen, reaction_time_s=self._t_r), approach

    def _worker_levels(self, g: BlockGeometry, approach: PairApproach, levels: np.ndarray) -> np.ndarray:
        """Each worker's own level after each sample, (T, n_workers), as the live monitor gives it
        (:class:`~coboguider.monitor.Monitor`): one worker's is the robot's; several each take the
        decision over their own pairs through a level filter of their own."""
        if len(self.worker_names) == 1:
            return levels[:, None]
        n_links = len(self.link_names)
        out = np.empty((len(g.t), len(self.worker_names)), dtype=np.int8)
        for w, (pairs, levels_filter) in enumerate(zip(self._worker_pairs, self._worker_filters)):
            own = None if self._t_r is None else self._t_r[pairs]
            d = decide(g.distance[:, pairs], approach.of_pairs(pairs), self.config.safety, reaction_time_s=own)
            deciding = pairs[d.pair]

            def pair_of(i: int, deciding: np.ndarray = deciding) -> tuple[str, str]:
                k = int(deciding[i])
                return self.body_names[k // n_links], self.link_names[k % n_links]

            out[:, w], _ = levels_filter.update_block(g.t, d.stop_margin, d.warn_margin, g.missing, pair_of)
        return out

    def process(self, g: BlockGeometry, dt: float) -> AssessedBlock:
        """Assess a block sample by sample (with the reasons), as the live step does
        (:meth:`~coboguider.monitor.LevelFilter.update_each`)."""
        d, approach = self._decide(g)
        n_links = len(self.link_names)
        bodies = [self.body_names[k] for k in (d.pair // n_links).tolist()]
        links = [self.link_names[k] for k in (d.pair % n_links).tolist()]

        def pair_names(k: int) -> tuple[str, str]:
            return self.body_names[k // n_links], self.link_names[k % n_links]

        levels, reasons = self.levels.update_each(g.t, d.stop_margin, d.warn_margin, g.missing, d.pair, pair_names)
        valid = np.array([m is None for m in g.missing], dtype=bool)
        self._accumulate(g, levels, valid, d.stop_margin, reasons, dt)
        direction = np.zeros((len(g.t), 3)) if g.direction is None else d.of_pair(g.direction)
        return AssessedBlock(
            levels,
            reasons,
            bodies,
            links,
            valid,
            d,
            cue_intensity(levels, d.intensity),
            direction,
            g.distance,
            self._worker_levels(g, approach, levels),
        )

    def assess(self, g: BlockGeometry, dt: float) -> None:
        """Assess a block for the metrics and episodes only: the same levels as :meth:`process`,
        from :meth:`LevelFilter.update_block`, vectorised over samples. The reasons are those of
        the samples where an episode may start (a level changes, a PSD breach begins), which
        depend on that sample alone."""
        d, _ = self._decide(g)
        n_links = len(self.link_names)

        def pair_of(i: int) -> tuple[str, str]:
            k = int(d.pair[i])
            return self.body_names[k // n_links], self.link_names[k % n_links]

        valid = np.array([m is None for m in g.missing])
        breach = valid & (d.stop_margin < 0.0)
        starts = breach & ~np.concatenate(([False], breach[:-1]))
        starts[:1] = True  # an episode open from the previous block, or a new one
        levels, reasons = self.levels.update_block(g.t, d.stop_margin, d.warn_margin, g.missing, pair_of, starts)
        self._accumulate(g, levels, valid, d.stop_margin, reasons, dt)

    def _accumulate(
        self,
        g: BlockGeometry,
        levels: np.ndarray,
        valid: np.ndarray,
        stop_margin: np.ndarray,
        reasons: Sequence[Reason | None],
        dt: float,
    ) -> None:
        """Add a block to the metrics and episodes (``dt``: the time base's period, s)."""
        m, s, n_links = self.metrics, self.config.safety, len(self.link_names)
        t, distance, missing = g.t, g.distance, g.missing
        near_pair = distance.argmin(axis=1)
        nearest = distance[np.arange(len(t)), near_pair]
        m.samples += len(t)
        m.valid_samples += int(valid.sum())
        m.time_warn_s += dt * int((levels == Level.WARN).sum())
        m.time_stop_s += dt * int((levels == Level.STOP).sum())
        m.missing_data_s += dt * int((~valid).sum())
        m.time_in_pdd_s += dt * int((valid & (nearest < s.pdd_m)).sum())
        if valid.any():
            d = distance[valid]
            m.min_distance_m = min(m.min_distance_m, float(d.min()))
            per_pair = d.min(axis=0)
            for k, value in enumerate(per_pair):
                link, body = self.link_names[k % n_links], self.body_names[k // n_links]
                m.min_distance_per_link_m[link] = min(m.min_distance_per_link_m[link], float(value))
                m.min_distance_per_body_m[body] = min(m.min_distance_per_body_m[body], float(value))
        conditions: dict[EventKind, np.ndarray] = {
            "WARN": levels == Level.WARN,
            "STOP": levels == Level.STOP,
            "PSD_BREACH": valid & (stop_margin < 0.0),
            "MISSING_DATA": ~valid,
        }
        nearest = np.where(valid, nearest, np.inf)
        for kind, active in conditions.items():
            self._track(kind, t, active, nearest, near_pair, missing, reasons)

    def _track(
        self,
        kind: EventKind,
        t: np.ndarray,
        active: np.ndarray,
        nearest: np.ndarray,
        near_pair: np.ndarray,
        missing: Sequence[Reason | None],
        reasons: Sequence[Reason | None],
    ) -> None:
        """Open, extend and close the episodes of ``kind`` over a chunk; an episode's reason is
        the missing data's, else the level's reason at its start."""
        if kind in self._open and not active[0]:
            self.episodes.append(self._open.pop(kind))
        edges = np.flatnonzero(np.diff(np.concatenate(([0], active.astype(np.int8), [0]))))
        n_links = len(self.link_names)
        for a, b in zip(edges[::2], edges[1::2]):
            episode = self._open.pop(kind, None) if a == 0 else None
            if episode is None:
                episode = Episode(kind, float(t[a]), float(t[a]), reason=missing[a] or reasons[a] or CLEAR)
                if kind == "WARN":
                    self.metrics.warn_onsets += 1
                elif kind == "STOP":
                    self.metrics.stop_onsets += 1
                elif kind == "PSD_BREACH":
                    self.metrics.psd_breaches += 1
            episode.t_end_s = float(t[b - 1])
            k = a + int(np.argmin(nearest[a:b]))
            if math.isfinite(nearest[k]) and not nearest[k] >= episode.min_distance_m:
                pair = int(near_pair[k])
                episode.min_distance_m = float(nearest[k])
                episode.body, episode.link = self.body_names[pair // n_links], self.link_names[pair % n_links]
            if b == len(t):
                self._open[kind] = episode
            else:
                self.episodes.append(episode)

    def close(self, t_end: float) -> None:
        """Close the episodes still open at the end of the recording."""
        for episode in self._open.values():
            episode.t_end_s = t_end
            self.episodes.append(episode)
        self._open.clear()
        self.episodes.sort(key=lambda e: (e.t_start_s, EVENT_KINDS.index(e.kind)))
