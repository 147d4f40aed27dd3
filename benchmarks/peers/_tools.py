"""The contenders of the peer benchmark, one runner each; every runner returns ms/step of the stepping phase.

* gridswarm — the Kuramoto scenario through `coordinator.launcher` (`_common.run_scenario`), with the exchange
  chosen by ``launch.exchange`` when that key exists; the coordinator's stepping time (first tick to the last
  closing report) over the steps.
* HELICS / mosaik — a driver script in the peer's venv (`helics_run.py`, `mosaik_run.py`) runs N agent processes
  on a `Spec` written from the same scenario; stepping = the last agent's last state out minus the last agent's
  start of stepping (setup, joining and teardown excluded; one system-wide monotonic clock). Their final phases
  must equal the reference run (gridswarm's own `rk4_step` on all N rows) to ≤ 1e-9 rad, or the run fails.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import tempfile
import typing
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from _common import free_endpoint, run_scenario
from _model import Spec
from _model import rk4_step as copied_rk4_step
from lockstep import SCENARIO, Workload, overrides

from gridswarm.agents.kuramoto import rk4_step
from gridswarm.config.scenario import LaunchConfig, load_scenario

HERE = Path(__file__).resolve().parent
TOLERANCE_RAD = 1e-9
DT = load_scenario(SCENARIO).run.dt  # s


@cache
def workload(n: int, steps: int) -> tuple[Workload, np.ndarray]:
    """The scenario's numbers for N and steps, and the reference final phases."""
    w, _ = Workload.of(n, steps, overrides(n, steps, DT, False))
    return w, w.reference()


def check_model_copy(n: int) -> None:
    """The peers' copy of the model (`_model.rk4_step`) must be bit-for-bit gridswarm's on this workload."""
    w, _ = workload(n, 1)
    u = np.broadcast_to(w.phase0, (n, n))
    args = (w.phase0, u, w.weight, w.omega, w.coupling[1] / n, w.dt)
    if not np.array_equal(copied_rk4_step(*args), rk4_step(*args)):
        raise RuntimeError("benchmarks/peers/_model.py no longer matches gridswarm.agents.kuramoto.rk4_step")


# -- gridswarm -----------------------------------------------------------------------------------------------
def exchanges() -> tuple[list[str], str | None]:
    """The values of ``launch.exchange`` and its default, or ([], None) while the key does not exist."""
    field = LaunchConfig.model_fields.get("exchange")
    if field is None:
        return [], None
    values = [v for v in typing.get_args(field.annotation) if isinstance(v, str)]
    return values, field.default if isinstance(field.default, str) else None


def run_gridswarm(n: int, steps: int, exchange: str | None, timeout_s: float) -> dict[str, Any]:
    w, _ = workload(n, steps)
    # joining is setup, not measured: a loaded machine may take long to start 64 Python processes
    extra = ["timing.join_timeout_s=300", *([] if exchange is None else [f"launch.exchange={exchange}"])]
    r = run_scenario(SCENARIO, "lockstep", [*overrides(n, steps, w.dt, False), *extra], timeout_s)
    return {"ms_per_step": r["ms_per_step"], "steps": steps, "dropped": r["dropped"], "exchange": r["exchange"]}


# -- peers ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PeerRun:
    """One peer configuration: which venv, which driver, which options."""

    peer: str  # "helics" | "mosaik"
    script: str
    args: tuple[str, ...] = ()
    network: bool = False  # the driver needs a free TCP port


def run_peer(python: Path, how: PeerRun, n: int, steps: int, timeout_s: float) -> dict[str, Any]:
    w, reference = workload(n, steps)
    with tempfile.TemporaryDirectory(prefix=f"gs-peer-{how.peer}-") as tmp:
        spec_path, out = Path(tmp) / "spec.json", Path(tmp) / "report.json"
        Spec(n, steps, w.dt, w.omega.tolist(), w.phase0.tolist(), w.weight.tolist(), list(w.coupling)).save(spec_path)
        port = ["--port", free_endpoint().rsplit(":", 1)[1]] if how.network else []
        cmd = [str(python), str(HERE / how.script), "--spec", str(spec_path), "--out", str(out), *port, *how.args]
        # its own process group: however the driver ends, no agent of it outlives this call
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            stdout, stderr = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired as exc:
            raise RuntimeError(f"{how.script} {' '.join(how.args)}: no result within {timeout_s:g} s") from exc
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if proc.returncode != 0 or not out.exists():
            tail = "\n".join((stderr or stdout).strip().splitlines()[-6:])
            raise RuntimeError(f"{how.script} {' '.join(how.args)} exited with {proc.returncode}:\n{tail}")
        agents = sorted(json.loads(out.read_text())["agents"], key=lambda a: a["index"])
    phases = np.array([a["phase"] for a in agents])
    error = float(np.max(np.abs(np.angle(np.exp(1j * (phases - reference))))))
    if len(agents) != n or not error <= TOLERANCE_RAD:
        raise RuntimeError(f"{how.peer} {' '.join(how.args)}: final phases differ from the reference by "
                           f"{error:.3g} rad (> {TOLERANCE_RAD:g}): not lockstep-correct")
    stepping = max(a["t_last"] for a in agents) - max(a["t_first"] for a in agents)
    return {"ms_per_step": 1e3 * stepping / steps, "steps": steps, "max_phase_error_rad": error}
