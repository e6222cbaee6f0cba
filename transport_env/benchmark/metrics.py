"""Control-theory metrics of one recorded episode.

Definitions (``v`` is the payload CoM velocity, the target direction is the one in force):
    converged / convergence_time_s: the earliest time from which, to the episode's
        end, |v| stays within ``SPEED_TOLERANCE`` of v_des and the direction of v
        within ``DIRECTION_TOLERANCE_DEG`` of the target direction.
    steady window: the last ``STEADY_FRACTION`` of the episode's samples
        (``steady_window``), the window of every steady-state metric below.
    speed_error_rel: mean of | |v| - v_des | / v_des over the steady window.
    heading_error_deg: mean |angle(v) - target direction| over the same window.
    in_band_fraction: the share of that window in which both tolerances hold. Separates
        a payload that settled (1.0) from one that hovers at the tolerances and counts
        as converged only because its last excursion happened early enough.
    yaw_rate_rms: RMS payload yaw rate over the same window, rad/s.
    lateral_drift_m: distance of the payload CoM from the desired line (through its
        start point, along the final target direction) at the episode's end.
    Grasp forces: ``F_i`` is the force grasp i applies to the payload (world frame, N),
        sampled once per control step, after it (``GlobalState.grasp_forces``);
        ``F_xy,i`` is its horizontal part. The vertical parts hold the payload up: at
        rest they add up to its weight m g, which no policy changes, so the horizontal
        part is what shows what a policy controls. ``sum_i F_xy,i`` is the net horizontal
        force on the payload, m times its horizontal acceleration (nothing else pushes
        it sideways while it is carried).
    max_grasp_force_N / mean_grasp_force_N: largest and mean 3D magnitude |F_i| over
        robots and the whole episode. Dominated by the weight each arm holds (about
        m g / N once the payload is carried evenly); kept apart, as the 3D total.
    max_grasp_force_xy_N: the largest horizontal magnitude |F_xy,i| over robots and the
        whole episode.
    mean_grasp_force_xy_N: the mean of |F_xy,i| over robots and the steady window.
    internal_force_N: the mean over the steady window of the team's internal
        (squeezing) force sum_i |F_xy,i| - |sum_i F_xy,i|: the horizontal force the
        grasps spend against each other rather than on moving the payload. 0 when every
        horizontal force points the same way; two robots pulling apart (or squeezing)
        with +F and -F give 2|F| and no net force. At constant velocity the net force is
        0, and the internal force is all of sum_i |F_xy,i|.
    max_internal_force_N: the largest internal force over the whole episode.
    With ``grasp_enabled=false`` there is no grasp and every grasp-force metric is 0.
    effort: mean over time and robots of the squared normalised action as the env
        applies it (clipped to [-1, 1]), summed over the three motors (0 = idle, 3 = every
        motor at full torque all the time). A failed robot's commands count, though its
        motors are limp: effort measures what the policy asks for.
    max_abs_arm_deg: the largest |phi| reached by any robot.
    arm_at_stop_fraction: the share of robot-samples in the steady window with an arm
        within ``ARM_LIMIT_MARGIN_DEG`` of its joint limit, i.e. on its stop. A
        controller that leans its arms on the stops has a rigid link it can push
        against, but a unilateral one: the arms bounce, and the payload speed with them.
    payload_grounded_fraction: the share of the episode's control steps after which the
        payload touched the floor (any MuJoCo contact between the payload and the floor).
        The robots are meant to carry it: anything above 0 means the floor took part
        of its weight. By default the first contact ends the episode
        (``payload_grounded``), so there it is 1 / (steps taken).
    recovery_time_s: for episodes with events (a mass change, a motor failure, the start
        of a new schedule leg), the longest over events of the time from the event
        until |v| stays within ``SPEED_TOLERANCE`` of v_des and its direction within
        ``RECOVERY_DIRECTION_TOLERANCE_DEG`` of the target direction, up to the next event or the end.
        None if there are no events or the payload never recovers from one.
    failure: None if converged, else the first that applies of the env's termination
        reason (tip_over, payload_drop, payload_grounded, unstable), ``arm_at_limit`` (an arm within
        ``ARM_LIMIT_MARGIN_DEG`` of its joint limit at the end: the manifold is
        unreachable there, paper Assumption IV.1) and ``not_converged``.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, Field, asdict, dataclass, field, fields

import numpy as np

from transport_env.config import event_step

SPEED_TOLERANCE = 0.05
DIRECTION_TOLERANCE_DEG = 2.0
STEADY_FRACTION = 0.25
ARM_LIMIT_MARGIN_DEG = 1.0
RECOVERY_DIRECTION_TOLERANCE_DEG = 3.0
ARM_AT_LIMIT = "arm_at_limit"
NOT_CONVERGED = "not_converged"


@dataclass
class Trajectory:
    """Per-control-step records of one episode (arrays over time, SI)."""

    time: np.ndarray  # (T,)
    payload_position: np.ndarray  # (T, 3) CoM
    payload_velocity: np.ndarray  # (T, 2)
    payload_yaw: np.ndarray  # (T,)
    payload_yaw_rate: np.ndarray  # (T,)
    robot_positions: np.ndarray  # (T, N, 2)
    robot_headings: np.ndarray  # (T, N)
    forward_speeds: np.ndarray  # (T, N)
    arm_angles: np.ndarray  # (T, N)
    grasp_forces: np.ndarray  # (T, N, 3)
    actions: np.ndarray  # (T, N, 3)
    diagnostics: dict[str, np.ndarray]  # name -> (T, N), from the policy if it offers any
    target_speeds: np.ndarray  # (T,) v_des in force at each step (it varies along a schedule)
    target_headings: np.ndarray  # (T,) target direction, rad
    termination_reason: str | None
    arm_limit: float
    event_times: tuple[float, ...] = ()  # mass changes, motor failures, schedule legs after the first
    payload_grounded_fraction: float = 0.0  # share of control steps with payload-floor contact
    control_dt: float = 0.01  # s, the env's control period: event windows are in control steps

    @property
    def steps(self) -> np.ndarray:
        """(T,) control steps taken at each sample: its time over ``control_dt``, rounded
        (exact: MuJoCo's accumulated time drifts by far less than a step)."""
        return np.rint(self.time / self.control_dt).astype(np.int64)

    @property
    def target_speed(self) -> float:
        """The final target speed."""
        return float(self.target_speeds[-1])

    @property
    def target_heading(self) -> float:
        """The final target direction, rad."""
        return float(self.target_headings[-1])


@dataclass(frozen=True)
class MetricInfo:
    """What a metric is, defined once on its ``EpisodeMetrics`` field; every table, CSV,
    plot and JSON summary of the metrics is derived from these.

    Attributes:
        label: what it is, for people ("convergence time").
        unit: its unit ("s", "deg"); "" for a pure number or a share.
        fmt: how one value prints (``transport demo``).
        column: its place among the per-policy columns of ``compare.summary_table``;
            None keeps it out of that table. A bool is shown as the share of episodes
            where it holds, anything else as the median over episodes.
        short: the column head ("median {short} [{unit}]" or, for a bool, "{short}").
        column_fmt: how the table cell prints.
        count_column: for a metric that is None in some episodes, the head of a column
            that counts the episodes where it is not; the columns appear only when one is.
        column_stat: "median" (over the episodes where it is defined), or "nonzero_mean"
            (one cell: the episodes where it is above zero, then the mean; the head is
            ``short`` as given).
        plot_log: None keeps it out of ``metrics.png``; else a box plot, log axis if True.
        mean_in_summary: its mean is in ``evaluation.summary`` (``transport evaluate``,
            training logs).
    """

    label: str
    unit: str = ""
    fmt: str = "{}"
    column: int | None = None
    short: str = ""
    column_fmt: str = "{}"
    count_column: str = ""
    column_stat: str = "median"
    plot_log: bool | None = None
    mean_in_summary: bool = False

    @property
    def title(self) -> str:
        """The label with its unit: "convergence time [s]"."""
        return f"{self.label} [{self.unit}]" if self.unit else self.label


def metric(default=MISSING, **info) -> Field:
    """An ``EpisodeMetrics`` field carrying its ``MetricInfo``."""
    return field(default=default, metadata={"metric": MetricInfo(**info)})


@dataclass(frozen=True)
class EpisodeMetrics:
    """The metrics of one episode; definitions in this module's docstring. Adding a metric
    is one field here: the CSV, the tables, the plots and the summaries follow."""

    seed: int = metric(label="seed")
    converged: bool = metric(label="converged", column=0, short="success", column_fmt="{:.0%}")
    convergence_time_s: float | None = metric(
        label="convergence time", unit="s", fmt="{:.2f}", column=1, short="conv. time",
        column_fmt="{:.1f}", plot_log=False)
    speed_error_rel: float = metric(
        label="speed error (last 25%)", fmt="{:.3%}", column=3, short="speed err.", column_fmt="{:.2%}",
        plot_log=True, mean_in_summary=True)
    heading_error_deg: float = metric(
        label="direction error (last 25%)", unit="deg", fmt="{:.3f}", column=4, short="dir. err.",
        column_fmt="{:.2f}", plot_log=True, mean_in_summary=True)
    yaw_rate_rms: float = metric(
        label="payload yaw-rate RMS", unit="rad/s", fmt="{:.5f}", column=5, short="yaw-rate RMS",
        column_fmt="{:.4f}", plot_log=True, mean_in_summary=True)
    lateral_drift_m: float = metric(label="lateral drift", unit="m", fmt="{:.4f}", mean_in_summary=True)
    # The 3D magnitudes stay in the CSV under their names; the tables and plots show the
    # horizontal ones, since the weight each arm holds dominates the 3D ones.
    max_grasp_force_N: float = metric(label="peak grasp force |F| (3D)", unit="N", fmt="{:.2f}")
    mean_grasp_force_N: float = metric(label="mean grasp force |F| (3D)", unit="N", fmt="{:.2f}")
    max_grasp_force_xy_N: float = metric(
        label="peak horizontal grasp force |F_xy|", unit="N", fmt="{:.2f}", column=6,
        short="peak horiz. grasp force", column_fmt="{:.2f}", plot_log=False)
    mean_grasp_force_xy_N: float = metric(
        label="horizontal grasp force |F_xy| (last 25%)", unit="N", fmt="{:.3f}", column=7,
        short="horiz. grasp force", column_fmt="{:.3f}", plot_log=False)
    internal_force_N: float = metric(
        label="internal force (last 25%)", unit="N", fmt="{:.3f}", column=8, short="internal force",
        column_fmt="{:.3f}", plot_log=False)
    max_internal_force_N: float = metric(
        label="peak internal force", unit="N", fmt="{:.2f}", column=9, short="peak internal force",
        column_fmt="{:.2f}", plot_log=False)
    effort: float = metric(
        label="effort", fmt="{:.4f}", column=10, short="effort", column_fmt="{:.3f}", plot_log=False,
        mean_in_summary=True)
    max_abs_arm_deg: float = metric(label="max |arm angle|", unit="deg", fmt="{:.1f}")
    failure: str | None = metric(label="failure")
    recovery_time_s: float | None = metric(
        None, label="recovery time", unit="s", fmt="{:.2f}", column=12, short="recovery", column_fmt="{:.1f}",
        count_column="recovered")
    in_band_fraction: float = metric(
        math.nan, label="in band (last 25%)", fmt="{:.1%}", column=2, short="in band", column_fmt="{:.0%}",
        mean_in_summary=True)
    arm_at_stop_fraction: float = metric(math.nan, label="arms on their stops (last 25%)", fmt="{:.1%}")
    payload_grounded_fraction: float = metric(
        0.0, label="payload on the floor", fmt="{:.1%}", column=11, column_fmt="{:.1%}",
        short="grounded (episodes, mean share of steps)", column_stat="nonzero_mean",
        mean_in_summary=True)

    def as_dict(self) -> dict:
        return asdict(self)


METRICS: dict[str, MetricInfo] = {f.name: f.metadata["metric"] for f in fields(EpisodeMetrics)}
"""Every metric's ``MetricInfo``, by field name, in field order."""


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def direction_error_deg(velocity: np.ndarray, heading) -> np.ndarray:
    """Signed angle of each velocity from ``heading`` (scalar or per row), deg."""
    return _wrap_deg(np.degrees(np.arctan2(velocity[:, 1], velocity[:, 0]) - heading))


def out_of_band(velocity: np.ndarray, target_speeds: np.ndarray, target_headings: np.ndarray,
                direction_tolerance_deg: float = DIRECTION_TOLERANCE_DEG) -> np.ndarray:
    """Per sample: is the payload's speed off by more than ``SPEED_TOLERANCE`` or its
    direction by more than ``direction_tolerance_deg``?"""
    speed = np.linalg.norm(velocity, axis=1)
    bad = np.abs(speed - target_speeds) > SPEED_TOLERANCE * np.maximum(target_speeds, 1e-9)
    bad |= np.abs(direction_error_deg(velocity, target_headings)) > direction_tolerance_deg
    return bad


def convergence_time(traj: Trajectory) -> float | None:
    bad = out_of_band(traj.payload_velocity, traj.target_speeds, traj.target_headings)
    if not bad.any():
        return _clean_time(traj.time[0])
    last_bad = int(np.flatnonzero(bad)[-1])
    if last_bad + 1 >= len(traj.time):
        return None
    return _clean_time(traj.time[last_bad + 1])


def _clean_time(t: float) -> float:
    # MuJoCo accumulates time step by step; 2.9299999999999 is 2.93 s.
    return round(float(t), 9)


def settling_time(traj: Trajectory, start_s: float, end_s: float,
                  direction_tolerance_deg: float = RECOVERY_DIRECTION_TOLERANCE_DEG) -> float | None:
    """Time after ``start_s``'s step from which speed and direction stay in tolerance until ``end_s``'s."""
    # The env's own rule for when an event is due (config.event_step), in step counts: the
    # sample whose accumulated time is 2.4999999999999 already runs under the leg at 2.5 s.
    steps = traj.steps
    start, end = event_step(start_s, traj.control_dt), event_step(end_s, traj.control_dt)
    window = (steps >= start) & (steps < end)
    if not window.any():
        return None
    after = steps[window] - start  # control steps since the event's
    bad = out_of_band(traj.payload_velocity[window], traj.target_speeds[window],
                      traj.target_headings[window], direction_tolerance_deg)
    if not bad.any():
        return 0.0
    last_bad = int(np.flatnonzero(bad)[-1])
    if last_bad + 1 >= len(after):
        return None
    return _clean_time(after[last_bad + 1] * traj.control_dt)


def recovery_time(traj: Trajectory) -> float | None:
    events = sorted(traj.event_times)
    if not events:
        return None
    ends = [*events[1:], float(traj.time[-1]) + 1.0]
    times = [settling_time(traj, start, end) for start, end in zip(events, ends, strict=True)]
    return None if any(t is None for t in times) else max(times)


def steady_window(n_samples: int) -> slice:
    """The samples of the steady window: the last ``STEADY_FRACTION`` of ``n_samples``."""
    return slice(int(n_samples * (1.0 - STEADY_FRACTION)), None)


def horizontal_grasp_forces(grasp_forces: np.ndarray) -> np.ndarray:
    """|F_xy,i| of each grasp, N: (..., N) from forces (..., N, 3)."""
    return np.linalg.norm(grasp_forces[..., :2], axis=-1)


def internal_force(grasp_forces: np.ndarray) -> np.ndarray:
    """The team's internal force sum_i |F_xy,i| - |sum_i F_xy,i|, N: (...) from forces (..., N, 3)."""
    total = horizontal_grasp_forces(grasp_forces).sum(axis=-1)
    net = np.linalg.norm(grasp_forces[..., :2].sum(axis=-2), axis=-1)
    # >= 0 by the triangle inequality; rounding leaves about -1e-16 where the forces are parallel.
    return np.maximum(total - net, 0.0)


def grasp_force_metrics(grasp_forces: np.ndarray, steady: slice) -> dict[str, float]:
    """The grasp-force fields of ``EpisodeMetrics`` from forces (T, N, 3) and the steady window."""
    magnitude = np.linalg.norm(grasp_forces, axis=-1)
    horizontal = horizontal_grasp_forces(grasp_forces)
    internal = internal_force(grasp_forces)
    return {
        "max_grasp_force_N": float(magnitude.max()),
        "mean_grasp_force_N": float(magnitude.mean()),
        "max_grasp_force_xy_N": float(horizontal.max()),
        "mean_grasp_force_xy_N": float(horizontal[steady].mean()),
        "internal_force_N": float(internal[steady].mean()),
        "max_internal_force_N": float(internal.max()),
    }


def episode_metrics(traj: Trajectory, seed: int) -> EpisodeMetrics:
    t_conv = convergence_time(traj)
    converged = t_conv is not None and traj.termination_reason is None
    steady = steady_window(len(traj.time))
    vel = traj.payload_velocity[steady]
    speed = np.linalg.norm(vel, axis=1)
    v_des = np.maximum(traj.target_speeds[steady], 1e-9)
    target_heading = traj.target_headings[steady]
    u = np.array([math.cos(traj.target_heading), math.sin(traj.target_heading)])
    offset = traj.payload_position[-1, :2] - traj.payload_position[0, :2]
    max_arm = float(np.degrees(np.abs(traj.arm_angles).max()))
    final_arm = float(np.degrees(np.abs(traj.arm_angles[-1]).max()))
    stop_deg = math.degrees(traj.arm_limit) - ARM_LIMIT_MARGIN_DEG
    at_stop = np.degrees(np.abs(traj.arm_angles[steady])) >= stop_deg
    if converged:
        failure = None
    elif traj.termination_reason is not None:
        failure = traj.termination_reason
    elif final_arm >= math.degrees(traj.arm_limit) - ARM_LIMIT_MARGIN_DEG:
        failure = ARM_AT_LIMIT
    else:
        failure = NOT_CONVERGED
    return EpisodeMetrics(
        seed=seed,
        converged=converged,
        convergence_time_s=t_conv if converged else None,
        speed_error_rel=float(np.mean(np.abs(speed - v_des) / v_des)),
        heading_error_deg=float(np.mean(np.abs(direction_error_deg(vel, target_heading)))),
        yaw_rate_rms=float(np.sqrt(np.mean(traj.payload_yaw_rate[steady] ** 2))),
        lateral_drift_m=float(abs(u[0] * offset[1] - u[1] * offset[0])),
        **grasp_force_metrics(traj.grasp_forces, steady),
        effort=float(np.mean(np.sum(traj.actions**2, axis=-1))),
        max_abs_arm_deg=max_arm,
        failure=failure,
        recovery_time_s=recovery_time(traj),
        in_band_fraction=float(1.0 - np.mean(out_of_band(vel, traj.target_speeds[steady], target_heading))),
        arm_at_stop_fraction=float(np.mean(at_stop)),
        payload_grounded_fraction=float(traj.payload_grounded_fraction),
    )
