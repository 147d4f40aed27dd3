"""Message types of the runtime itself: the coordinator's channels and every agent's status and links."""

from __future__ import annotations

from gridswarm.wire import Field, MessageType, register_all

RUN = MessageType(
    "coord.run",
    {
        "run_id": Field("str"),
        "mode": Field("str"),
        "epoch_ns": Field("int", lo=0, doc="wall time of step 0, ns since the Unix epoch"),
        "seed": Field("int"),
        "dt": Field("float", lo=0.0, doc="step, s of simulated time"),
        "steps": Field("int", lo=0),
        "speed": Field("float", lo=0.0, doc="simulated seconds per wall second"),
    },
    "The coordinator announces a run once every expected participant is ready.",
)
TICK = MessageType(
    "coord.tick",
    {
        "k": Field("int", lo=0, doc="step index"),
        "refs": Field("map", doc="references in force for this step"),
        "lost": Field("strs", required=False, doc="agents lost so far: drop them from coupling"),
        "board": Field("any", required=False, doc="exchange = board: channel → the coupled values of step k-1 "
                       "(gridswarm.state_board)"),
    },
    "Lockstep barrier: agents compute step k with neighbour values of step k-1.",
)
REF = MessageType("coord.ref", {"refs": Field("map")}, "References from the timeline (real-time mode).")
CLOCK = MessageType(
    "coord.clock",
    {"rate": Field("float", lo=0.0, doc="playback rate"), "paused": Field("int", lo=0, hi=1, doc="1 while paused")},
    "A replay's position as simulated time (t_sim), published by `gridswarm replay --zenoh --clock`.",
)
EVENT = MessageType("coord.event", {"name": Field("str"), "refs": Field("map")}, "A timeline event.")
PACE = MessageType(
    "coord.pace",
    {
        "late": Field("int", lo=0, doc="agents whose newest states went out more than a step after they were due"),
        "agents": Field("int", lo=0, doc="agents held to the schedule (the lost and the restarting are not)"),
        "worst_lag_s": Field("float", lo=0.0, doc="the largest of those delays, s of wall time"),
        "max_lag_s": Field("float", lo=0.0, doc="timing.max_lag_s: at this delay the run stops"),
    },
    "Real time, once a second while agents fall behind their schedule (and once when they are back on it).",
)
STATUS = MessageType(
    "coord.status",
    {
        "state": Field("str", doc="end | abort"),
        "reason": Field("str", required=False),
        "published_by_key": Field("map", required=False, doc="the coordinator's own count per key"),
        "agents": Field("strs", required=False, doc="agents whose closing report the coordinator holds"),
    },
    "Run state changes.",
)
AGENT_STATUS = MessageType(
    "agent.status",
    {
        "state": Field("str", doc="done | failed"),
        "pid": Field("int"),
        "host": Field("str"),
        "published": Field("int", lo=0),
        "received": Field("int", lo=0),
        "dropped": Field("map", doc="dropped messages by reason"),
        "overruns": Field("int", lo=0),
        "steps": Field("int", lo=0),
        "published_by_key": Field("map", required=False, doc="count per key, for the recorder's acknowledgement"),
        "links_unsent": Field("int", lo=0, required=False,
                              doc="link reports not sent: longer than the wire carries (senders past ≈ 1 400)"),
        "intake_full": Field("int", lo=0, required=False,
                             doc="real time: steps whose read of the process's queued states found the queue full"),
        "cpu_s": Field("float", lo=0.0, required=False,
                       doc="CPU seconds of the agent's process, all its threads, from its first step to this report"),
    },
    "An agent's closing report.",
)
LINKS = MessageType(
    "agent.links",
    {
        "channel": Field("str", required=False, doc="the channel these links carry"),
        "src": Field("strs"),
        "received": Field("ints", lo=0),
        "lost": Field("ints", lo=0, doc="seq gaps"),
        "duplicated": Field("ints", lo=0),
        "reordered": Field("ints", lo=0),
        "delay_p50_ms": Field("floats"),
        "delay_p99_ms": Field("floats"),
        "delay_max_ms": Field("floats"),
    },
    "Incoming link measurements, one entry per neighbour (delay = receive − t_pub).",
)
RECORDER_STATUS = MessageType(
    "recorder.status",
    {
        "state": Field("str", doc="failed: the recorder cannot write and stops"),
        "reason": Field("str", doc="what happened, naming the file and what it keeps"),
        "kept_messages": Field("int", lo=0, doc="messages in the file's complete chunks"),
        "lost_messages": Field("int", lo=0, doc="messages received but not written"),
    },
    "The recorder's own failure: the coordinator aborts the run with its reason.",
)
CHECKPOINT = MessageType(
    "agent.checkpoint",
    {
        "ids": Field("strs", doc="the agents of the process, in row order"),
        "x": Field("floats", doc="their full state rows after step seq, flattened"),
    },
    "A process's state (faults.on_agent_lost = restart), on its first agent's key: what it resumes from.",
)
RESUME = MessageType(
    "coord.resume",
    {
        "ids": Field("strs", doc="the agents of the restarted process"),
        "k": Field("int", lo=0, doc="the next step they publish (lockstep: the step the barrier waits for)"),
        "since": Field("int", lo=0, doc="step of the checkpoint x"),
        "x": Field("floats", doc="their checkpointed state rows, flattened"),
        "refs": Field("map", doc="the references in force at step k (lockstep: tick k's)"),
        "cols": Field("ints", lo=0, doc="population columns of the board values carried (their in-neighbours)"),
        "fields": Field("strs", doc="'channel.field' of each block of len(cols) values"),
        "prev": Field("floats", required=False, doc="lockstep on the mesh: the values of step k-1"),
        "now": Field("floats", required=False, doc="the newest values (lockstep on the mesh: step k of the others)"),
        "run": Field("any", doc="the run announcement (coord.run body) the process missed"),
    },
    "A restarted process rejoins a running run: its checkpoint and its neighbours' values from the board.",
)

register_all([RUN, TICK, REF, CLOCK, EVENT, PACE, STATUS, AGENT_STATUS, LINKS, RECORDER_STATUS, CHECKPOINT, RESUME])
