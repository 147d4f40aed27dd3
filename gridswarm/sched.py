"""CPU scheduling of a swarm's processes.

A lockstep run has no deadlines, only a barrier: what counts is the CPU a step costs, not how soon a woken
process runs. Under the default policy every wake-up (a tick reaching N agents, N states reaching the
coordinator) may preempt whoever is running, and on 2 cores with 64 agent processes that preemption is most of
the context switches of a step. ``SCHED_BATCH`` keeps fair shares but does not preempt on wake-up
(``launch.sched = "normal"`` turns it off; ``benchmarks/lockstep.py --sched normal`` measures the difference).
Real time keeps the default policy: there a late wake-up is an overrun.
"""

from __future__ import annotations

import os

from gridswarm.config.scenario import Scenario


def apply(scenario: Scenario) -> str:
    """Set this process's policy for the run (before any thread starts: threads inherit it); returns the policy
    in force, "batch" or "normal"."""
    if scenario.launch.sched == "normal" or scenario.mode != "lockstep" or not hasattr(os, "SCHED_BATCH"):
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except OSError:  # a kernel or container that refuses it: the run is only slower, and says so
        return "normal"
    return "batch"
