"""The level's hysteresis: raised at once, released only when held clear long enough.

Sequential by nature (a release depends on how long the margins have stayed clear), so it
is the one part of the decision that is not a pure function over leading axes; it takes the
margins of :func:`~coboguider.monitor.decide` one sample at a time (:meth:`LevelFilter.update`,
the live step) or a block at a time with the same result: :meth:`LevelFilter.update_each` (replay's
per-sample log: every sample's level and reason, in one call of the compiled core where it is built)
and :meth:`LevelFilter.update_block` (the audit: the levels, vectorised over samples).
"""

from __future__ import annotations

import bisect
import logging
from collections.abc import Callable, Sequence

import numpy as np

from coboguider.config import SafetyConfig
from coboguider.core.reasons import CLEAR, STARTING, Reason
from coboguider.core.state import Level
from coboguider.kinematics.compiled import CORE, CORE_REASON

log = logging.getLogger(__name__)

_CARRIED, _MISSING, _CLEAR, _INSIDE_PSD, _INSIDE_HPF, _BAND, _HELD = range(7)
"""The compiled ``level_filter_block``'s reason codes (``pair_core.cpp``'s ``FilterReason``)."""


def inside(body: str, link: str, level: Level) -> Reason:
    """The reason of a level raised (or released to WARN) by ``body`` inside ``link``'s PSD (STOP) or HPF."""
    return Reason("proximity", f"{body} inside {link} {'PSD' if level == Level.STOP else 'HPF'}")


def in_band(body: str, link: str) -> Reason:
    """The reason of a STOP released to WARN with ``body`` outside ``link``'s HPF, within its hysteresis band."""
    return Reason("hold", f"{body} within the hysteresis band of {link} HPF")


class LevelFilter:
    """Hysteresis on the level: raised at once, released only when held clear long enough.

    A level is released when every pair has been ``hysteresis_m`` beyond the boundary that
    raised it for ``release_hold_s``. It starts at STOP (nothing assessed yet). Logs one
    line per level change and per new bad-input reason unless ``announce`` is False
    (offline replays report events in files instead).
    """

    def __init__(self, safety: SafetyConfig, announce: bool = True):
        self._announce = announce
        self._hysteresis_m = safety.hysteresis_m
        self._hold_s = safety.release_hold_s
        self.level = Level.STOP
        self.reason = STARTING
        self._release_since: float | None = None
        self._by_proximity = False
        """The level was raised by a body inside a boundary (not by bad input or start-up): a
        held level then says so in its reason."""

    def update(self, now: float, stop_margin: float, warn_margin: float, body: str, link: str) -> Level:
        """New level from the smallest margins to the PSD and HPF boundaries (m, < 0 inside).

        Args:
            now: time, s.
            stop_margin: min over pairs of ``d - d_ps``, m.
            warn_margin: min over pairs of ``d - d_ha``, m.
            body, link: the pair the margins point at, for the reason.
        """
        if stop_margin < 0.0:
            raw = Level.STOP
        elif warn_margin < 0.0:
            raw = Level.WARN
        else:
            raw = Level.CLEAR
        level = self.level
        if raw >= level:
            self._release_since = None
            if raw != Level.CLEAR:
                self._set(raw, inside(body, link, raw))
                self._by_proximity = True
            else:
                self._set(raw, CLEAR)
            return raw
        h = self._hysteresis_m
        held = Level.STOP if stop_margin < h else Level.WARN if warn_margin < h else Level.CLEAR
        if held >= level:
            self._release_since = None
        elif self._release_since is None:
            self._release_since = now
        elif now - self._release_since >= self._hold_s:
            self._release_since = None
            if held == Level.CLEAR:
                self._set(held, CLEAR)
            elif warn_margin < 0.0:
                self._set(held, inside(body, link, Level.WARN))
            else:
                self._set(held, in_band(body, link))
            return self.level
        if self._by_proximity:
            self.reason = self._held(level, body, link)
        return self.level

    def _held(self, level: Level, body: str, link: str) -> Reason:
        """The reason of a level raised by ``body`` near ``link`` and held by the hysteresis."""
        zone = "PSD" if level == Level.STOP else "HPF"
        return Reason(
            "hold",
            f"held {level.name}: {body} left {link} {zone}; released once "
            f"{self._hysteresis_m:g} m beyond it for {self._hold_s:g} s",
        )

    def update_each(
        self,
        t: np.ndarray,
        stop_margin: np.ndarray,
        warn_margin: np.ndarray,
        missing: Sequence[Reason | None],
        pair: np.ndarray,
        pair_names: Callable[[int], tuple[str, str]],
        compiled: bool | None = None,
    ) -> tuple[np.ndarray, list[Reason]]:
        """The level and its reason after each sample of a block, as :meth:`update` (and
        :meth:`force_stop` at a sample whose input is missing) called at every sample give them.

        Where the compiled core is built (:mod:`coboguider.kinematics.compiled`) and the filter
        does not log (``announce`` off), the block is one call of its ``level_filter_block``: the
        same comparisons in the same arithmetic, the same levels and reasons (the calls here stay
        the reference, ``tests/test_level_filter.py``). ``compiled``: None that choice, False the
        calls, True the core.

        Args:
            t: sample times, s, increasing, (T,).
            stop_margin, warn_margin: as in :meth:`update`, m, (T,).
            missing: per sample None, or why its input is missing (STOP).
            pair: the deciding pair of each sample, int (T,); ``pair_names`` gives its (body, link).

        Returns:
            the level after each sample, int8 :class:`~coboguider.core.state.Level` values, (T,),
            and its reason after each sample.

        Raises:
            ValueError: ``compiled`` is True and the core is not available (says why).
        """
        core = CORE if compiled or (compiled is None and not self._announce) else None
        if compiled and core is None:
            raise ValueError(f"the compiled core is not available ({CORE_REASON})")
        if core is None:
            names: dict[int, tuple[str, str]] = {}
            levels = np.empty(len(t), dtype=np.int8)
            reasons: list[Reason] = []
            for i, (now, stop, warn, k, why) in enumerate(
                zip(np.asarray(t).tolist(), stop_margin.tolist(), warn_margin.tolist(), pair.tolist(), missing)
            ):
                if why is None:
                    body, link = names[k] if k in names else names.setdefault(k, pair_names(k))
                    levels[i] = self.update(now, stop, warn, body, link)
                else:
                    self.force_stop(why)
                    levels[i] = Level.STOP
                reasons.append(self.reason)
            return levels, reasons
        n, since = len(t), self._release_since
        levels, codes, refs, level, releasing, since_s, by_proximity = core.level_filter_block(
            t,
            stop_margin,
            warn_margin,
            np.fromiter((m is not None for m in missing), dtype=bool, count=n),
            np.asarray(pair, dtype=np.int64),
            int(self.level),
            since is not None,
            0.0 if since is None else since,
            self._by_proximity,
            self._hysteresis_m,
            self._hold_s,
        )
        reasons = []
        if n:  # a Reason per run of samples that share one
            runs = np.flatnonzero((np.diff(codes) != 0) | (np.diff(refs) != 0) | (np.diff(levels) != 0)) + 1
            starts, ends = [0, *runs.tolist()], [*runs.tolist(), n]
            firsts = zip(codes[starts].tolist(), refs[starts].tolist(), levels[starts].tolist())
            for a, b, (code, ref, at) in zip(starts, ends, firsts):
                reasons += [self._reason_of(code, ref, Level(at), missing, pair_names)] * (b - a)
            self.reason = reasons[-1]
        self.level = Level(level)
        self._release_since = since_s if releasing else None
        self._by_proximity = by_proximity
        return levels, reasons

    def _reason_of(
        self,
        code: int,
        ref: int,
        level: Level,
        missing: Sequence[Reason | None],
        pair_names: Callable[[int], tuple[str, str]],
    ) -> Reason:
        """The :class:`Reason` of a compiled ``level_filter_block`` reason code (its ``FilterReason``)
        and reference (a missing input's sample, else a pair) at a sample of ``level``."""
        if code == _CARRIED:
            return self.reason
        if code == _MISSING:
            why = missing[ref]
            assert why is not None
            return why
        if code == _CLEAR:
            return CLEAR
        body, link = pair_names(ref)
        if code == _INSIDE_PSD:
            return inside(body, link, Level.STOP)
        if code == _INSIDE_HPF:
            return inside(body, link, Level.WARN)
        if code == _BAND:
            return in_band(body, link)
        assert code == _HELD, f"unknown reason code {code}"
        return self._held(level, body, link)

    def update_block(
        self,
        t: np.ndarray,
        stop_margin: np.ndarray,
        warn_margin: np.ndarray,
        missing: Sequence[Reason | None],
        pair_of: Callable[[int], tuple[str, str]],
        visit: np.ndarray | None = None,
    ) -> tuple[np.ndarray, list[Reason | None]]:
        """The levels of a block of samples, exactly as :meth:`update` (and :meth:`force_stop`
        for a sample whose input is missing) called at every sample would give them.

        :meth:`update` and :meth:`force_stop` are called only at the samples that can change
        the filter's state (level, release start); the samples in between keep the level.
        A sample leaves a settled state (no release pending) at level ``L`` unchanged when
        its raw level is ``L``, or below ``L`` while the hysteresis still holds ``L``; during
        a release it changes the state only when the hysteresis holds ``L`` again or the
        hold time is over. Visiting a sample that leaves the state unchanged changes nothing
        but the reason, so ``visit`` adds samples whose reason is wanted.

        Args:
            t: sample times, s, increasing, (T,).
            stop_margin, warn_margin: as in :meth:`update`, m, (T,).
            missing: per sample None, or why its input is missing (STOP).
            pair_of: sample index -> (body, link) the margins point at, for the reasons.
            visit: samples to visit in any case, bool (T,).

        Returns:
            the level after each sample, int8 :class:`~coboguider.core.state.Level` values, (T,), and
            the reason after each visited sample (None at the others). A reason that depends on
            earlier samples ("held ...") may differ from :meth:`update`'s at every sample; one
            set by the sample itself (a rise, a release, missing input) is the same.
        """
        n, h = len(t), self._hysteresis_m
        bad = np.array([m is not None for m in missing], dtype=bool)
        raw = np.where(stop_margin < 0.0, Level.STOP, np.where(warn_margin < 0.0, Level.WARN, Level.CLEAR))
        held = np.where(stop_margin < h, Level.STOP, np.where(warn_margin < h, Level.WARN, Level.CLEAR))
        raw[bad] = held[bad] = Level.STOP  # force_stop changes the state as a raw STOP does
        index = np.arange(n)

        def next_true(mask: np.ndarray) -> np.ndarray:
            """For each sample, the first index at or after it where ``mask`` holds (n: none)."""
            return np.minimum.accumulate(np.where(mask, index, n)[::-1])[::-1]

        forced = np.zeros(n, dtype=bool) if visit is None else np.asarray(visit, dtype=bool)
        settled_change = {L: next_true(forced | ~((raw == L) | ((raw < L) & (held >= L)))) for L in Level}
        release_cancel = {L: next_true(forced | (held >= L)) for L in (Level.WARN, Level.STOP)}
        times = t.tolist()
        out = np.empty(n, dtype=np.int8)
        reasons: list[Reason | None] = [None] * n
        i = 0
        while i < n:
            level, since = self.level, self._release_since
            if since is None:
                j = int(settled_change[level][i])
            else:
                hold_over = bisect.bisect_left(times, True, lo=i, key=lambda now: now - since >= self._hold_s)
                j = min(int(release_cancel[level][i]), hold_over)
            out[i:j] = level
            if j >= n:
                break
            why = missing[j]
            if why is not None:
                self.force_stop(why)
            else:
                self.update(times[j], float(stop_margin[j]), float(warn_margin[j]), *pair_of(j))
            out[j], reasons[j] = self.level, self.reason
            i = j + 1
        return out, reasons

    def force_stop(self, reason: Reason) -> None:
        """STOP because the input is bad; the release then needs a full hold again.

        Logged when the level changes or the problem does (its :attr:`~Reason.key`, the text
        before the first ``:``), not at every step of one episode (whose numbers change).
        """
        self._release_since = None
        self._by_proximity = False
        if self._announce and (self.level != Level.STOP or reason.key != self.reason.key):
            log.warning("STOP: %s", reason.text)
        self.level, self.reason = Level.STOP, reason

    def _set(self, level: Level, reason: Reason) -> None:
        if self._announce and level != self.level:
            log.log(logging.WARNING if level == Level.STOP else logging.INFO, "%s: %s", level.name, reason.text)
        self.level, self.reason = level, reason
