"""The utility coordinator: announces the run, drives its steps, ends it and writes the summary.

`driver` (the lockstep and real-time drive) composes parts that each own their state and lock: `intake` (the
states as they arrive, and the barrier), `losses` (the loss policy), `restarts` (checkpoints and resumes),
`outbox` (what it publishes), `summary` (summary.json) and `wakeup` (what the driver waits on).
"""
