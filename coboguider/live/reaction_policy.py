"""The robot reaction policy: level, bracelet health and stop confirmation -> robot commands.

A pure function (:func:`react`) of the newest inputs and the previous :class:`ReactionState`;
:class:`coboguider.live.reactions.RobotReactions` carries its commands out and feeds back whether
the robot is at rest and whether a command failed. Times are ``time.monotonic()`` seconds.

Rules:

- *Effective level*: the monitor's level; STOP while the bracelet is unreachable and
  ``on_lost = "stop"``.
- *STOP onset*: the first reaction of the chain (``reaction``, then ``escalation``) is sent.
- *Confirmation*: the stop is confirmed once it is *held*: the robot at rest (every joint slower
  than ``rest_speed_rad_s`` in fresh samples for 0.1 s: ``coboguider.live.reactions.REST_HOLD_S``)
  and the controller's own state showing a reaction sent in force (safety mode, runtime state,
  slider and output read back: :mod:`coboguider.io.robot.stop_evidence`). If it is not held
  ``stopping_time_s`` after a command was sent, or the command failed, the same reaction is sent
  again up to ``stop_retries`` times, then the next reaction of the chain; when the chain is used
  up the stop is *unconfirmed* (logged and recorded; the commands stay in force). The note of
  each retry says why (what was read back).
- *Watched for the whole STOP*: once confirmed, motion (a fresh sample above the rest speed) or
  a controller state that no longer shows the stop in force is a *lost* note, and the stop is
  sent again at once (counted as a retry, so it escalates as above) and confirmed afresh.
- *Leaving STOP*: the reactions sent in the episode are released in the order the robot can
  follow: the safeguard output back high first, then (with ``auto_resume``) an unlock of its
  protective stop and ``play`` for a program CoboGuider paused (which wait for safety NORMAL).
  A release that fails is sent again after :data:`RELEASE_RETRY_S` (doubling), with the ones
  after it, up to :data:`RELEASE_ATTEMPTS` times; then an *unreleased* note (the robot stays
  stopped, the safe side). A new STOP drops what is still to release.
- *Speed slider*: ``warn_speed_fraction`` while WARN or STOP (with ``speed_scaling``) and while
  the bracelet is unreachable (``on_lost = "slow"``); 0.01 while a ``slider`` stop is in
  force. It is never raised while the level is not CLEAR, and goes back up only once CLEAR
  has held for ``slider_release_s`` (at once when the bracelet returns to a level CLEAR that long).
- *Separation scaling* (``separation_scaling``, ISO/TS 15066 speed and separation monitoring):
  the slider follows the separation instead: ``s × slider_ratio``, with ``s`` the robot's reported
  speed scaling (RTDE ``speed_scaling``; where it is not known, the slider last commanded) and
  ``slider_ratio`` the share of its current speed the robot may keep so that ``S_p <= d`` for every
  pair once the slider is in force (the separation predicted ``T_lead`` ahead,
  :func:`~coboguider.core.field.iso_allowed_robot_speed_ahead`): the actual speed over ``s`` is the
  programmed one, so the slider is the allowed share of the *programmed* speed, and a robot ramping
  up after a release is held to it. Rounded down to a whole percent, never below 0.01 and never
  above the caps above. It is lowered at once and raised by at most ``slider_raise_per_s`` per
  second, never while STOP; while the robot stands still (``s = 0``) with no link approaching, its
  programmed speed is unknown and the slider is held. Where the separation *now* allows less than
  ``slider_stop_below`` of the programmed speed (``s × speed_ratio``) the effective level is STOP
  (the configured stop reaction); the prediction alone never is. What the slider was lowered to
  while a STOP was in force belongs to that STOP (the robot is held by the stop; the lower slider
  is a second layer should the stop fail) and is released with it: the slider goes back to its
  value at the STOP onset, or straight to what the separation allows where that is more and known
  (the robot still moving; the controller ramps it up within its limits, which the prediction's
  rise allows for), and follows the separation from there.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from coboguider.config import CellConfig
from coboguider.core.state import Level
from coboguider.core.ur_models import MIN_SPEED_FRACTION

RELEASE_ORDER = ("safeguard_output", "protective_stop", "pause")
"""The order releases are sent in: the safety input first (play is refused while it is low)."""
RELEASE_RETRY_S = 1.0
"""A failed release is sent again this long after (doubling with each attempt), s."""
RELEASE_ATTEMPTS = 5
"""Attempts of a release before it is given up (an ``unreleased`` note)."""


@dataclass(frozen=True)
class ReactionSettings:
    """The policy's parameters (SI units).

    Attributes:
        chain: the reaction, then the escalation chain.
        stop_retries: attempts of a reaction beyond the first before escalating.
        stopping_time_s: the robot must be at rest this long after a command was sent, s.
        slider_release_s: CLEAR must hold this long before the slider goes back up, s.
        speed_scaling: slow down (``warn_speed_fraction``) while WARN or STOP.
        warn_speed_fraction: speed slider while WARN, in [0.01, 1].
        bracelet_lost: ``"slow"`` or ``"stop"`` while the bracelet is unreachable.
        auto_resume: release pauses and protective stops when the level leaves STOP.
        separation_scaling: the slider follows the separation (speed and separation monitoring).
        slider_stop_below: with ``separation_scaling``, a slider below this is a STOP, in [0.01, 1].
        slider_raise_per_s: with ``separation_scaling``, the slider's largest rise per second.
    """

    chain: tuple[str, ...]
    stop_retries: int = 1
    stopping_time_s: float = 1.0
    slider_release_s: float = 0.5
    speed_scaling: bool = False
    warn_speed_fraction: float = 0.3
    bracelet_lost: str = "slow"
    auto_resume: bool = False
    separation_scaling: bool = False
    slider_stop_below: float = 0.05
    slider_raise_per_s: float = 4.0

    @classmethod
    def of(cls, config: CellConfig, auto_resume: bool) -> ReactionSettings:
        r = config.robot
        return cls(
            (r.reaction, *r.escalation),
            r.stop_retries,
            r.stopping_time_s,
            r.slider_release_s,
            r.speed_scaling,
            r.warn_speed_fraction,
            config.haptic.on_lost,
            auto_resume,
            r.separation_scaling,
            r.slider_stop_below,
            r.slider_raise_per_s,
        )


@dataclass(frozen=True)
class StopEpisode:
    """A STOP in force. Times in s.

    Attributes:
        onset_t: when the level became STOP.
        step: index in the chain of the reaction last sent.
        attempt: attempts of that reaction so far (1 = the first).
        sent_t: when it was sent.
        sent: reactions sent in this episode, in order (each once).
        confirmed_t: when the robot was seen at rest, or None.
        unconfirmed: the chain is used up without the robot at rest.
        slider_before: the speed slider at the onset, in [0.01, 1] (restored when the STOP ends).
    """

    onset_t: float
    step: int
    attempt: int
    sent_t: float
    sent: tuple[str, ...]
    confirmed_t: float | None = None
    unconfirmed: bool = False
    slider_before: float = 1.0


@dataclass(frozen=True)
class ReactionState:
    """What the policy remembers between two calls.

    Attributes:
        stop: the STOP in force, or None.
        slider: speed slider last commanded, in [0.01, 1].
        clear_since_t: since when the effective level has been CLEAR (s), or None.
        slider_t: when the slider last changed (or, while STOP, the last call; raised at the rate
            limit, when that ramp reached its value), s; None before.
        releasing: releases sent but not yet done, in :data:`RELEASE_ORDER`.
        release_attempt: attempts of those so far; release_t: when they were last sent, s.
    """

    stop: StopEpisode | None = None
    slider: float = 1.0
    clear_since_t: float | None = None
    slider_t: float | None = None
    releasing: tuple[str, ...] = ()
    release_attempt: int = 0
    release_t: float = 0.0


@dataclass(frozen=True)
class Command:
    """One thing to do or to note.

    Attributes:
        kind: ``"stop"`` / ``"release"`` (send, ``mode`` says which reaction), ``"slider"``
            (``value``), or the notes ``"confirmed"`` / ``"unconfirmed"`` / ``"lost"`` (a
            confirmed stop no longer held) / ``"unreleased"`` (nothing to send).
        mode: the reaction concerned.
        value: slider fraction, or for the notes the time since the STOP onset, s.
        note: why (for the log and the record).
    """

    kind: str
    mode: str = ""
    value: float = 0.0
    note: str = ""


def effective_level(level: Level, bracelet_ok: bool, s: ReactionSettings, separation_slider: float = 1.0) -> Level:
    """The level the robot reacts to: STOP while the bracelet is lost and ``bracelet_lost == "stop"``,
    and with ``separation_scaling`` where the separation would need a slider below ``slider_stop_below``."""
    if not bracelet_ok and s.bracelet_lost == "stop":
        return Level.STOP
    if s.separation_scaling and separation_slider < s.slider_stop_below:
        return Level.STOP
    return level


def separation_slider(scaling: float, speed_ratio: float) -> float:
    """The slider at which the robot keeps ``S_p <= d`` for every pair: the robot's speed scaling
    (its actual speed's share of the programmed one) times the share of its actual speed it may
    keep, rounded down to a whole percent, in [0.01, 1]."""
    if not speed_ratio < math.inf:
        return 1.0
    return min(1.0, max(MIN_SPEED_FRACTION, math.floor(scaling * max(speed_ratio, 0.0) * 100.0) / 100.0))


def react(
    state: ReactionState,
    level: Level,
    bracelet_ok: bool,
    at_rest: bool,
    failed: bool,
    now: float,
    s: ReactionSettings,
    speed_ratio: float = math.inf,
    slider_ratio: float | None = None,
    speed_scaling: float | None = None,
    *,
    why_not: str = "",
    lost: str = "",
    released: tuple[str, ...] = (),
) -> tuple[ReactionState, list[Command]]:
    """The next state and the commands to carry out, in order.

    Args:
        state: the previous state.
        level: the monitor's newest level.
        bracelet_ok: the bracelet is reachable.
        at_rest: the stop is held: the robot at rest in fresh samples and (where the caller reads
            it) the controller's state showing a reaction sent in force.
        failed: the last stop command sent was refused or not answered in time.
        now: the current time, s.
        s: the settings.
        speed_ratio: the newest assessment's share of its speed the robot may keep
            (:attr:`~coboguider.core.state.Assessment.speed_ratio`; used with ``separation_scaling``).
        slider_ratio: the same with the separation predicted as far ahead as the slider takes to be
            in force (:attr:`~coboguider.core.state.Assessment.slider_ratio`); None: ``speed_ratio``.
        speed_scaling: the robot's reported speed scaling, in [0, 1]; None: not known (the slider
            last commanded stands for it).
        why_not: why the stop is not held (what was read back), for the notes.
        lost: evidence that a confirmed stop no longer holds the robot (empty: none).
        released: the releases carried out since the last call (the others of
            ``state.releasing`` failed).
    """
    # the slider the robot runs at once no STOP holds it: a STOP's own lowering ends with it
    running = state.slider if state.stop is None else max(state.slider, state.stop.slider_before)
    scaling = running if speed_scaling is None else speed_scaling
    ahead = speed_ratio if slider_ratio is None else slider_ratio
    target, now_allows, standing = 1.0, 1.0, False
    if s.separation_scaling:
        now_allows = separation_slider(scaling, speed_ratio)
        standing = speed_scaling is not None and speed_scaling <= 0.0 and not ahead < math.inf
        target = running if standing else separation_slider(scaling, ahead)
    level = effective_level(level, bracelet_ok, s, now_allows)
    commands: list[Command] = []
    stop, follow_from = state.stop, state
    releasing = tuple(m for m in state.releasing if m not in released)
    attempt, release_t = state.release_attempt, state.release_t
    if level == Level.STOP:
        stop = _keep_stopping(stop, at_rest, failed, now, s, commands, state.slider, why_not, lost)
        releasing = ()
    elif stop is not None:
        releasing = tuple(
            m
            for m in RELEASE_ORDER
            if m in stop.sent and (m == "safeguard_output" or (s.auto_resume and m in ("pause", "protective_stop")))
        )
        commands += [Command("release", mode, note="level left STOP") for mode in releasing]
        attempt, release_t = 1, now
        # released to what the separation allows (the controller ramps the robot up to it); held where unknown
        follow_from = dataclasses.replace(state, slider=running if standing else max(running, target))
        stop = None
    elif releasing and now - release_t >= RELEASE_RETRY_S * 2 ** (attempt - 1):
        if attempt < RELEASE_ATTEMPTS:
            attempt, release_t = attempt + 1, now
            commands += [Command("release", mode, note=f"retry {attempt - 1}: release not done") for mode in releasing]
        else:
            commands.append(
                Command("unreleased", releasing[0], note=f"{' -> '.join(releasing)} not done after {attempt} attempts")
            )
            releasing = ()
    clear_since = (state.clear_since_t if state.clear_since_t is not None else now) if level == Level.CLEAR else None
    cap = _cap(level, bracelet_ok, stop, s)
    ramp_t: float | None = None
    if s.separation_scaling:
        slider, ramp_t = _follow_separation(follow_from, min(cap, target), level, now, s)
    elif clear_since is not None and now - clear_since >= s.slider_release_s:
        slider = cap
    else:
        slider = min(state.slider, cap)
    slider_stop = any(c.kind == "stop" and c.mode == "slider" for c in commands)  # it sets the slider itself
    if slider != state.slider and not slider_stop:
        commands.append(
            Command(
                "slider",
                value=slider,
                note=level.name if not s.separation_scaling else f"{level.name}: separation allows {target:.2f}",
            )
        )
    changed = slider != state.slider or state.slider_t is None or level == Level.STOP
    slider_t = (now if ramp_t is None else ramp_t) if changed else state.slider_t
    return ReactionState(stop, slider, clear_since, slider_t, releasing, attempt, release_t), commands


def _keep_stopping(
    stop: StopEpisode | None,
    held: bool,
    failed: bool,
    now: float,
    s: ReactionSettings,
    commands: list[Command],
    slider: float,
    why_not: str,
    lost: str,
) -> StopEpisode:
    if stop is None:
        mode = s.chain[0]
        commands.append(Command("stop", mode, note="STOP onset"))
        return StopEpisode(now, 0, 1, now, (mode,), slider_before=slider)
    if stop.unconfirmed:
        return stop
    if stop.confirmed_t is not None:
        if not lost:
            return stop
        commands.append(Command("lost", s.chain[stop.step], now - stop.onset_t, lost))
        return _send_again(dataclasses.replace(stop, confirmed_t=None), now, s, commands, f"lost: {lost}")
    if held:
        commands.append(Command("confirmed", s.chain[stop.step], now - stop.onset_t, "robot at rest, stop in force"))
        return dataclasses.replace(stop, confirmed_t=now)
    late = now - stop.sent_t > s.stopping_time_s
    if not (failed or late):
        return stop
    why = "command failed" if failed else f"not held {s.stopping_time_s:g} s after the command"
    return _send_again(stop, now, s, commands, f"{why}: {why_not}" if why_not else why)


def _send_again(stop: StopEpisode, now: float, s: ReactionSettings, commands: list[Command], why: str) -> StopEpisode:
    """The same reaction again while it has retries left, else the next of the chain, else unconfirmed."""
    if stop.attempt <= s.stop_retries:
        mode = s.chain[stop.step]
        commands.append(Command("stop", mode, note=f"retry {stop.attempt}: {why}"))
        return dataclasses.replace(stop, attempt=stop.attempt + 1, sent_t=now)
    if stop.step + 1 < len(s.chain):
        mode = s.chain[stop.step + 1]
        commands.append(Command("stop", mode, note=f"escalation from {s.chain[stop.step]}: {why}"))
        sent = stop.sent + (mode,) if mode not in stop.sent else stop.sent
        return dataclasses.replace(stop, step=stop.step + 1, attempt=1, sent_t=now, sent=sent)
    commands.append(
        Command("unconfirmed", s.chain[stop.step], now - stop.onset_t, f"chain {' -> '.join(s.chain)} used up: {why}")
    )
    return dataclasses.replace(stop, unconfirmed=True)


def _follow_separation(
    state: ReactionState, upper: float, level: Level, now: float, s: ReactionSettings
) -> tuple[float, float | None]:
    """The slider with separation scaling: lowered at once to ``upper``, raised towards it by at
    most ``slider_raise_per_s`` per second since it last changed (in whole percents), never while
    STOP; and, for a rise short of ``upper``, the time the ramp reached the new value (s; None:
    now), so that the rounding to whole percents does not slow the ramp."""
    if upper <= state.slider or level == Level.STOP:
        return min(state.slider, upper), None
    elapsed = 0.0 if state.slider_t is None else max(now - state.slider_t, 0.0)
    raised = math.floor((state.slider + s.slider_raise_per_s * elapsed) * 100.0 + 1e-9) / 100.0
    if raised >= upper or state.slider_t is None:
        return upper if raised >= upper else raised, None
    return raised, state.slider_t + (raised - state.slider) / s.slider_raise_per_s


def _cap(level: Level, bracelet_ok: bool, stop: StopEpisode | None, s: ReactionSettings) -> float:
    """The highest slider the level, the bracelet and a slider stop allow."""
    cap = 1.0
    if s.speed_scaling and level != Level.CLEAR:
        cap = s.warn_speed_fraction
    if not bracelet_ok and s.bracelet_lost == "slow":
        cap = min(cap, s.warn_speed_fraction)
    if stop is not None and "slider" in stop.sent:
        cap = MIN_SPEED_FRACTION
    return cap
