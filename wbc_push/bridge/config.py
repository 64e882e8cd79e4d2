"""The runner's settings: the task file's `[runner]` table, every key validated (an unknown one is an error
naming the file, the key and the keys allowed)."""

from __future__ import annotations

from dataclasses import dataclass

from wbc_push.config import ConfigError
from wbc_push.taskfile import ControllerConfig, TaskConfig, task_table


@dataclass(frozen=True)
class RunnerConfig:
    """See `[runner]` in `wbc_push/tasks/default.toml` for what each number means."""

    ramp_s: float
    ramp_again_s: float
    ramp_gain_start: float
    ramp_torque_start: float
    stale_after_periods: int
    max_safe_run_s: float
    lost_connection_s: float
    stop_damping_s: float
    max_tilt_rad: float
    max_joint_velocity_radps: float
    max_body_rate_radps: float


def load_runner_config(tasks: TaskConfig | ControllerConfig) -> RunnerConfig:
    """The `[runner]` table of the task file behind `tasks` (what it extends included)."""
    sec = task_table(tasks, "runner")
    stale = sec.number("stale_after_periods", low=1, high=10_000)
    if stale != int(stale):
        raise ConfigError(sec.file_of("stale_after_periods"), "runner.stale_after_periods", "an integer >= 1", stale)
    config = RunnerConfig(
        ramp_s=sec.number("ramp_s", low=0.0, high=60.0),
        ramp_again_s=sec.number("ramp_again_s", low=0.0, high=60.0),
        ramp_gain_start=sec.number("ramp_gain_start", low=0.0, high=1.0),
        ramp_torque_start=sec.number("ramp_torque_start", low=0.0, high=1.0),
        stale_after_periods=int(stale),
        max_safe_run_s=sec.number("max_safe_run_s", low=0.0, high=60.0),
        lost_connection_s=sec.number("lost_connection_s", low=1e-3, high=600.0),
        stop_damping_s=sec.number("stop_damping_s", low=0.0, high=60.0),
        max_tilt_rad=sec.number("max_tilt_rad", low=0.0, high=3.2),
        max_joint_velocity_radps=sec.number("max_joint_velocity_radps", low=0.0),
        max_body_rate_radps=sec.number("max_body_rate_radps", low=0.0),
    )
    return config
