"""Which liveliness tokens a process declares, read against the process plan."""

from __future__ import annotations

import pytest

from gridswarm.errors import GridswarmError, MissingAgentsError
from gridswarm.participants import token_holders
from gridswarm.plan import ProcessPlan

IDS = [f"tcl/{i}" for i in range(7)]
GROUPS = ProcessPlan.from_ids(IDS, 3, bridges=[["tcl/6", "tcl/5"]]).login_groups()


def test_a_process_of_the_plan_holds_one_token_named_for_its_first_agent() -> None:
    assert token_holders(["tcl/0", "tcl/1", "tcl/2"], GROUPS) == ["tcl/0"]
    assert token_holders(["tcl/5", "tcl/6"], GROUPS) == ["tcl/6"]  # the bridge's, its ids in another order
    assert token_holders(["coord/0"], GROUPS) == ["coord/0"]


def test_a_process_outside_the_plan_holds_one_per_agent_and_part_of_a_shard_host_is_refused() -> None:
    singles = ProcessPlan.from_ids(IDS, 1).login_groups()
    assert token_holders(["tcl/0", "tcl/1"], singles) == ["tcl/0", "tcl/1"]  # a bridge left out of launch.bridges
    with pytest.raises(GridswarmError, match="puts tcl/3 and 1 more in one process"):
        token_holders(["tcl/3"], GROUPS)


def test_a_failed_join_names_the_missing_agents_and_their_processes() -> None:
    error = MissingAgentsError("coord/0 waiting", ["tcl/3", "tcl/4"], 30, ["tcl/3+1"])
    assert str(error) == "coord/0 waiting: 2 missing after 30 s (in the processes tcl/3+1): tcl/3, tcl/4"
