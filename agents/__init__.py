"""Device families: pure vectorized models of the thesis's devices, each behind the kernel's `Family` contract.

`FAMILIES` is the registry the kernel reads (by name, so the kernel never imports a model): family name → the
module that defines its ``FAMILY``. A module listed here that cannot be imported is an error, never skipped.
"""

FAMILIES: dict[str, str] = {
    "kuramoto": "gridswarm.agents.kuramoto",
    "inverter": "gridswarm.agents.inverter.family",
    "tcl": "gridswarm.agents.tcl.family",
    "tcl_net": "gridswarm.agents.tcl.net",
    "generator": "gridswarm.agents.generator.family",
}
