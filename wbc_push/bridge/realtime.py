"""Making a real-time loop's process fit for one: optional SCHED_FIFO priority, and the garbage collector's
long-lived objects frozen before the loop starts (a full collection of the controller's objects takes
milliseconds, more than a 2 ms tick)."""

from __future__ import annotations

import gc
import os


def prepare_process(priority: int | None) -> str:
    """Freeze what the garbage collector tracks now; with `priority` (1-99), run this process under Linux's
    SCHED_FIFO at that priority (needs CAP_SYS_NICE; an OSError naming the reason otherwise). Returns the
    scheduling policy now in force, for the report."""
    gc.collect()
    gc.freeze()
    if priority is None:
        return "SCHED_OTHER"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        raise OSError(f"--priority {priority}: SCHED_FIFO refused ({exc}); run without --priority, or with "
                      "CAP_SYS_NICE") from exc
    return f"SCHED_FIFO {priority}"
