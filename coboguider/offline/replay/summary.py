"""The shape of a replay's ``summary.json`` (what :func:`~coboguider.offline.replay.replay`
returns), as typed dictionaries: the JSON file is this dictionary as it is, and the code that
reads a summary (the command line, the study's analysis) is checked against the same names."""

from __future__ import annotations

from typing import Any, Literal, TypedDict, get_args

Method = Literal["whole_arm", "tcp_only"]
"""The two methods a replay runs: CoboGuider's whole arm, and the paper's TCP-only baseline."""
METHODS: tuple[Method, ...] = get_args(Method)
"""Both methods, whole arm first (the order of ``summary.json``, the audit's rows, the study's tables)."""


class _BagTopic(TypedDict, total=False):
    topic: str
    """A ROS bag's topic the input came from (bags only)."""


class InputFile(_BagTopic):
    """One input: its file name and SHA-256, samples kept, whether its velocities were derived
    (not in the file), and the bad rows skipped per reason."""

    file: str
    sha256: str
    samples: int
    derived_velocity: bool
    skipped_rows: dict[str, int]


class ReplayInputs(TypedDict):
    """The robot trace and each body part's."""

    robot: InputFile
    bodies: dict[str, InputFile]


class _BagTime(TypedDict, total=False):
    time: str
    """A ROS bag's time stamps: the messages' headers or the bag's record times (bags only)."""


class ReplayOptions(_BagTime):
    """How the replay ran: the method of ``assessment.csv``, the time base (``"recorded"`` or
    ``"uniform"`` at ``rate_hz``, Hz), bad rows skipped, body traces in the mocap frame."""

    primary: Method
    retime: str
    rate_hz: float | None
    skip_bad_rows: bool
    mocap_frame: bool


class TimeBase(TypedDict):
    """The monitor's time base: first and last step, s, the number of steps and their period, s."""

    t_start_s: float
    t_end_s: float
    samples: int
    period_s: float


class StopCounts(TypedDict):
    """A method's STOP episodes: proximity and fail-safe counts, the count per
    ``"<category>: <reason>"``, and the same as one line."""

    proximity: int
    fail_safe: int
    by_reason: dict[str, int]
    text: str


class _CheckedPoses(TypedDict, total=False):
    max_disagreement_m: float
    """The largest disagreement between the model's TCP and the recorded one, m (NaN: no row)."""
    max_at_t_s: float
    """The trace time of that row, s."""
    limit_m: float
    """The model check's limit, m."""
    samples_beyond_limit: int
    """Rows beyond the limit (the replay STOPs around each)."""


class ModelCheckSummary(_CheckedPoses):
    """The model check over the robot trace's recorded TCP poses: rows checked, and the STOP
    reason of the largest disagreement ("" within the limit), or why there is no check (then
    ``samples`` is 0 and the other values are absent)."""

    samples: int
    reason: str


class _AfterTheRun(TypedDict, total=False):
    compute_path: str
    """Which implementation computed the geometry (the compiled core or the reference)."""
    frame: str
    """The frame of the body positions (:func:`~coboguider.offline.replay.frame_note`)."""
    model_check: ModelCheckSummary
    """The recorded TCP poses against the model
    (:meth:`~coboguider.offline.replay.trace_check.TraceCheck.summary`), or why there is none."""


class ReplaySummary(_AfterTheRun):
    """``summary.json``: the configuration used (``parameters``, ``dataclasses.asdict`` of the
    ``CellConfig``; ``reaction_times``: each worker's ``t_r``), the options, the inputs, the time base, per method ``dataclasses.asdict`` of
    its :class:`~coboguider.offline.replay.MethodMetrics` and its STOPs; ``compute_path``,
    ``frame`` and ``model_check`` are added once the run is over (a replay always writes them)."""

    parameters: dict[str, Any]
    options: ReplayOptions
    inputs: ReplayInputs
    time_base: TimeBase
    metrics: dict[Method, dict[str, Any]]
    stops: dict[Method, StopCounts]
    reaction_times: dict[str, dict[str, float | str]]
    """Each worker's HPF reaction time ``t_r`` (s) and where it comes from
    (:meth:`~coboguider.config.CellConfig.reaction_times`)."""
