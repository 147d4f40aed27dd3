"""One HELICS run of the peer benchmark (run inside the HELICS venv by `run.py`): a broker in this process, N
federate processes (`helics_agent.py`); writes {"agents": [per-agent report, …]} as JSON to ``--out`` (HELICS
logs to stdout).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import helics as h
from _model import Spec

HERE = Path(__file__).resolve().parent


def main(spec_path: str, core: str, broker_args: str, port: int | None, timeout_s: float) -> dict:
    n = Spec.load(spec_path).n
    # A unique name (ipc: the shared-memory queue) and, for network cores, a free port: concurrent runs never meet.
    name = f"gsbench{os.getpid()}"
    address = f"--port={port}" if port else ""
    broker = h.helicsCreateBroker(core, name, f"--federates={n} --loglevel=error {address} {broker_args}".strip())
    core_args = f"--broker_address=127.0.0.1 --brokerport={port}" if port else f"--brokername={name}"
    procs = [subprocess.Popen([sys.executable, str(HERE / "helics_agent.py"), "--spec", spec_path, "--index",
                               str(i), "--core", core, f"--core-args={core_args}"], stdout=subprocess.PIPE, text=True)
             for i in range(n)]
    try:
        reports = []
        for i, p in enumerate(procs):
            out, _ = p.communicate(timeout=timeout_s)
            if p.returncode != 0 or not out.strip():
                raise RuntimeError(f"HELICS agent {i} exited with code {p.returncode}")
            reports.append(json.loads(out.strip().splitlines()[-1]))
        h.helicsBrokerWaitForDisconnect(broker, int(timeout_s * 1000))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        h.helicsBrokerFree(broker)
        h.helicsCloseLibrary()
    return {"agents": reports}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="one HELICS run (internal to run.py)")
    ap.add_argument("--spec", required=True)
    ap.add_argument("--core", default="zmq")
    ap.add_argument("--broker-args", default="")
    ap.add_argument("--port", type=int)
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--out", required=True, help="JSON report file")
    a = ap.parse_args()
    Path(a.out).write_text(json.dumps(main(a.spec, a.core, a.broker_args, a.port, a.timeout)))
