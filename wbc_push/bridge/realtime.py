"""Making a real-time loop's process fit for one: optional SCHED_FIFO priority, and a garbage collector that
never pauses inside a tick.

CPython's automatic collector stops the process when it decides to: a full (generation 2) collection of the
controller's objects measured 47-106 ms in one tick of a walk here, and a 50 ms gap in the stream is an
interruption to the controller (its stages restart, and a walk under way ends). So `quiet_gc` collects
once and freezes what exists (the long-lived objects of the controller and the world), then turns the
automatic collector off; `collect_young()` is called by the loop after a tick's command is written, in the
slack before the next tick: it collects generation 0 when it has grown past its usual threshold, and
generation 1 every tenth time. Reference counting frees everything that is not in a cycle; cycles that live
long enough to reach generation 2 are not collected while the loop runs (a slow leak, if any).
"""

from __future__ import annotations

import gc
import os

_YOUNG_THRESHOLD = 700          # CPython's default generation-0 threshold
_MIDDLE_EVERY = 10
_young = 0


def quiet_gc() -> None:
    """Collect, freeze the survivors, turn automatic collection off (see the module): call it right before
    the loop, once everything long-lived exists."""
    gc.collect()
    gc.freeze()
    gc.disable()


def set_priority(priority: int | None, cpu: int | None = None) -> str:
    """With `priority` (1-99), run this thread under Linux's SCHED_FIFO at that priority (needs CAP_SYS_NICE;
    an OSError naming the reason otherwise); with `cpu`, on that CPU only. Threads started after inherit both,
    so call it before a transport starts its own (Cyclone DDS's receive threads). Returns the policy now in
    force, for the report.

    Two SCHED_FIFO loops on one CPU can pass the kernel's real-time budget (sched_rt_runtime_us, 95 % of each
    second): the kernel then stops them for the rest of the second ("sched: RT throttling activated"), 50 ms
    here, a stream interruption. Pinning each loop to its own CPU keeps each CPU's real-time share lower."""
    where = ""
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as exc:
            raise OSError(f"--cpu {cpu}: {exc}") from exc
        where = f" on CPU {cpu}"
    if priority is None:
        return "SCHED_OTHER" + where
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        raise OSError(f"--priority {priority}: SCHED_FIFO refused ({exc}); run without --priority, or with "
                      "CAP_SYS_NICE") from exc
    return f"SCHED_FIFO {priority}{where}"


def collect_young() -> None:
    """The young generations' collection, between ticks (see the module)."""
    global _young
    if gc.get_count()[0] < _YOUNG_THRESHOLD:
        return
    _young += 1
    gc.collect(1 if _young % _MIDDLE_EVERY == 0 else 0)
