"""Network-case importer: coupling matrix and natural frequencies of a real power network (thesis 4.10–4.12).

ANDES (PyPI ``andes``) reads the case (PSS/E ``.raw`` + ``.dyr``) and solves its power flow; the rest is here:

1. generator EMFs behind transient reactance, E_i = V_i + (r_a + j x'_d) I_i, from the power-flow injections;
2. loads as constant admittances y_L = (P_L − j Q_L) / |V_L|² (ANDES's GENCLS runs convert PQ loads so too);
3. the bus admittance matrix of every line in service, augmented by the internal nodes 1/(r_a + j x'_d);
4. Kron reduction to the internal nodes, Y = Y_gg − Y_gb Y_bb⁻¹ Y_bg.

With Y_ij = G_ij + j B_ij the classical machine  M_i ω̇_i = P_m,i − P_e,i − D_i (ω_i − 1),  δ̇_i = Ω_n (ω_i − 1)
(system per unit, Ω_n = 2π f_n) becomes exactly the Kuramoto–Sakaguchi form of `gridswarm.agents.generator.model`:

    J_i δ̈_i = ω_i − α_i δ̇_i + Σ_j k_ij sin(δ_j − δ_i − λ_ij),
    J_i = M_i/Ω_n,  α_i = D_i/Ω_n,  k_ij = E_i E_j |Y_ij|,  ω_i = P_m,i − E_i² G_ii,  λ_ij = atan2(G_ij, B_ij).

Dividing by J_i Ω (the thesis's J Ω) gives (4.12)'s k_ij = E_i E_j |Y_ij| / (J Ω). The thesis's lossless
reading keeps |Y_ij| and drops λ (`NetworkCase.system(lossless=True)`).

ANDES writes the code it generates to ``$HOME/.andes/pycode`` unless given a ``pycode_path``; `load_andes`
always gives one (`pycode_dir`, in the system's temporary folder), so nothing lands in the user's home.
"""

from __future__ import annotations

import fcntl
import logging
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gridswarm.agents.generator.systems import System

Array = np.ndarray
PF_TOL = 1e-12  # ANDES's own TDS checks its initialisation against tol = 1e-9: the flow must be tighter
Z_EPS = 1e-8  # ANDES's Line equations use 1/((r + 1e-8) + j(x + 1e-8)); so do we, to build ANDES's very network


@dataclass(frozen=True)
class NetworkCase:
    """Generators of a solved network, reduced to their internal nodes (system per unit, angles in rad)."""

    names: tuple[str, ...]
    areas: Array  # area of each generator's bus
    emf: Array  # |E_i|
    delta0: Array  # arg E_i: the rotor angles of the power flow
    pm: Array  # P_m,i = P_e,i of the power flow
    inertia: Array  # J_i = M_i / Ω_n, pu·s²/rad
    damping: Array  # α_i = D_i / Ω_n, pu·s/rad
    y: Array  # Kron-reduced admittance (n, n), complex
    f_n: float  # nominal frequency, Hz

    def system(self, lossless: bool = False) -> System:
        """The CC-Kuramoto `System`; ``lossless`` is the thesis's reading (|Y_ij|, no phase lag)."""
        k = self.emf[:, None] * self.emf[None, :] * np.abs(self.y)
        np.fill_diagonal(k, 0.0)
        lag = np.zeros_like(k) if lossless else np.arctan2(self.y.real, self.y.imag)
        np.fill_diagonal(lag, 0.0)
        omega = self.pm - self.emf**2 * self.y.real.diagonal()
        name = "network_lossless" if lossless else "network"
        return System(name, k, omega, self.areas, self.inertia, self.damping, lag)

    def family_table(self, lossless: bool = False, conformist: bool = True) -> dict[str, Any]:
        """The ``[generator]`` scenario table of this case (``system = "custom"``), starting at the power flow.
        ``conformist``: one area (the physical network has no contrarian lines); else the case's own areas."""
        s = self.system(lossless)
        return {
            "system": "custom", "k": s.k.tolist(), "lag": s.lag.tolist(), "omega": s.omega.tolist(),
            "areas": [1] * s.n if conformist else s.areas.tolist(), "inertia": s.inertia.tolist(),
            "damping": s.damping.tolist(), "start": "given", "delta0": self.delta0.tolist(), "rate0": 0.0,
        }

    def electrical_power(self, delta: Array) -> Array:
        """P_e,i = Re(E_i conj(Σ_j Y_ij E_j)) at rotor angles ``delta``."""
        e = self.emf * np.exp(1j * delta)
        return np.real(e * np.conj(self.y @ e))


def pycode_dir() -> Path:
    """Where ANDES's generated code is kept between runs: per ANDES version, in the temporary folder."""
    import andes

    return Path(tempfile.gettempdir()) / f"gridswarm-andes-{andes.__version__}" / "pycode"


@contextmanager
def _exclusive(path: Path) -> Iterator[None]:
    """Serialize code generation: two processes writing one pycode folder would corrupt it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.parent / "codegen.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def load_andes(raw: str | Path, dyr: str | Path, pycode_path: str | Path | None = None) -> Any:
    """An ANDES system with the power flow solved to `PF_TOL`. The first load in a fresh ``pycode_path``
    generates ANDES's code (seconds); ANDES's log goes no further than errors, and to no file."""
    import andes

    logging.getLogger("andes").setLevel(logging.ERROR)
    code = Path(pycode_path) if pycode_path is not None else pycode_dir()
    with _exclusive(code):
        ss = andes.load(str(raw), addfile=str(dyr), no_output=True, default_config=True, pycode_path=str(code))
    if ss is None:
        raise ValueError(f"ANDES could not read {raw} + {dyr}")
    ss.PFlow.config.tol = PF_TOL
    if not ss.PFlow.run():
        raise ValueError(f"the power flow of {raw} did not converge")
    return ss


def shipped_case(name: str = "kundur") -> tuple[Path, Path]:
    """The ``.raw`` and GENCLS ``.dyr`` files ANDES ships for a case (``kundur``: the two-area system)."""
    import andes

    return Path(andes.get_case(f"{name}/{name}.raw")), Path(andes.get_case(f"{name}/{name}_gencls.dyr"))


def shipped_trips(ss: Any) -> list[tuple[float, str]]:
    """(t, line idx) of every line the case's own Toggle events switch."""
    return [(float(t), str(dev)) for t, dev, model, u in
            zip(ss.Toggle.t.v, ss.Toggle.dev.v, ss.Toggle.model.v, ss.Toggle.u.v, strict=True)
            if model == "Line" and u]


def bus_admittance(ss: Any, out_of_service: tuple[str, ...] = ()) -> Array:
    """Y_bus (nb, nb) of the lines in service (π model, off-nominal taps, phase shifters) and fixed shunts, from
    ANDES's parameters (system per unit)."""
    line = ss.Line
    pos = {b: i for i, b in enumerate(ss.Bus.idx.v)}
    a1 = np.array([pos[b] for b in line.bus1.v])
    a2 = np.array([pos[b] for b in line.bus2.v])
    u = line.u.v * np.array([idx not in out_of_service for idx in line.idx.v])
    y_sh = u * (line.g.v + 1j * line.b.v) / 2
    y1 = u * (line.g1.v + 1j * line.b1.v)
    y2 = u * (line.g2.v + 1j * line.b2.v)
    y12 = u / ((line.r.v + Z_EPS) + 1j * (line.x.v + Z_EPS))
    m = line.tap.v * np.exp(1j * line.phi.v)
    nb = len(pos)
    y = np.zeros((nb, nb), complex)
    np.add.at(y, (a1, a1), (y12 + y1 + y_sh) / np.abs(m) ** 2)
    np.add.at(y, (a1, a2), -y12 / np.conj(m))
    np.add.at(y, (a2, a1), -y12 / m)
    np.add.at(y, (a2, a2), y12 + y2 + y_sh)
    if ss.Shunt.n:  # fixed shunts (capacitor banks): y = g + j b, b > 0 capacitive as in ANDES
        idx = np.array([pos[b] for b in ss.Shunt.bus.v])
        np.add.at(y, (idx, idx), ss.Shunt.u.v * (ss.Shunt.g.v + 1j * ss.Shunt.b.v))
    return y


def kron_reduce(y_aug: Array, keep: int) -> Array:
    """Eliminate every node after the first ``keep`` (no injection there): Y_kk − Y_kr Y_rr⁻¹ Y_rk."""
    a, b, c, d = y_aug[:keep, :keep], y_aug[:keep, keep:], y_aug[keep:, :keep], y_aug[keep:, keep:]
    return a - b @ np.linalg.solve(d, c)


def network_case(ss: Any, out_of_service: tuple[str, ...] = ()) -> NetworkCase:
    """Reduce a solved ANDES system with classical (GENCLS) machines; ``out_of_service`` lines are left out
    of the network (e.g. after a trip), with E, P_m and the loads' admittances kept from the power flow."""
    gen = ss.GENCLS
    if gen.n == 0:
        raise ValueError("the case has no GENCLS machines; load its *_gencls.dyr")
    pos = {b: i for i, b in enumerate(ss.Bus.idx.v)}
    v = ss.Bus.v.v * np.exp(1j * ss.Bus.a.v)
    injected = {}
    for static in (ss.PV, ss.Slack):
        for bus, p, q in zip(static.bus.v, static.p.v, static.q.v, strict=True):
            injected[bus] = p - 1j * q  # conj(S) of the generator's injection
    gb = np.array([pos[b] for b in gen.bus.v])
    current = np.array([injected[b] for b in gen.bus.v]) / np.conj(v[gb])
    z_int = gen.ra.v + 1j * gen.xd1.v
    emf = v[gb] + current * z_int
    y_bus = bus_admittance(ss, out_of_service)
    load = np.array([pos[b] for b in ss.PQ.bus.v])
    np.add.at(y_bus, (load, load), ss.PQ.u.v * (ss.PQ.p0.v - 1j * ss.PQ.q0.v) / np.abs(v[load]) ** 2)
    ng, nb = gen.n, len(pos)
    y_aug = np.zeros((ng + nb, ng + nb), complex)
    y_aug[ng:, ng:] = y_bus
    g_idx = np.arange(ng)
    y_int = 1.0 / z_int
    y_aug[g_idx, g_idx] += y_int
    y_aug[ng + gb, ng + gb] += y_int
    y_aug[g_idx, ng + gb] -= y_int
    y_aug[ng + gb, g_idx] -= y_int
    y_red = kron_reduce(y_aug, ng)
    omega_n = 2 * np.pi * ss.config.freq
    area_of_bus = dict(zip(ss.Bus.idx.v, ss.Bus.area.v, strict=True))
    return NetworkCase(
        names=tuple(str(i) for i in gen.idx.v),
        areas=np.array([int(area_of_bus[b]) for b in gen.bus.v]),
        emf=np.abs(emf),
        delta0=np.angle(emf),
        pm=np.real(emf * np.conj(current)),
        inertia=gen.M.v / omega_n,
        damping=gen.D.v / omega_n,
        y=y_red,
        f_n=float(ss.config.freq),
    )
