"""Two linear models for the tube scheme beyond small examples (``mgmpc.examples.linear_models``).

* :func:`thermal_model`: a 3-state resistor-capacitor model of a room (air, wall and slab
  temperatures as deviations from a set point, in K), heated through the air; dt = 900 s. Its
  slow wall and slab modes give an LQR closed loop (``Q = I``, ``R = 1``) with spectral radius
  0.977, so the tube's mRPI approximation needs ``s = 120`` terms for ``alpha = 0.05``.
* :func:`mass_chain_model`: four masses in a line joined by springs and dampers, each pushed by
  an actuator with a first-order lag (position, velocity, actuator force per mass: 12 states,
  4 inputs); dt = 0.1 s.

Both return a :class:`~mgmpc.model.LinearModel` with box state and input sets, and
:data:`THERMAL_DISTURBANCE` / :data:`MASS_CHAIN_DISTURBANCE` give disturbance half-widths by
state name for ``TubeScheme``.

* :func:`rc_air_chain_toml`: a two-stage problem file with a hidden state: a 3-state RC model
  (air, wall, slab; dt = 1) for 2 steps, then an air-only model ``Ta+ = Ta + h`` whose input is
  the total heat entering the air, ``h = 0.1 (Tw - Ta) + 0.05 (Ts - Ta) + 0.5 q``. Wall and slab
  are hidden from the coarse model; :data:`RC_AIR_HEAT_BOUND` is the largest uniformly
  consistent heat bound (derived in ``tests/framework/test_consistency.py``).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from mgmpc.model import LinearModel
from mgmpc.sets import Box

__all__ = ["thermal_model", "mass_chain_model", "THERMAL_DISTURBANCE", "MASS_CHAIN_DISTURBANCE",
           "rc_air_chain_toml", "RC_AIR_HEAT_BOUND"]

#: The largest heat bound b of :func:`rc_air_chain_toml` for which uniform model consistency
#: holds: ``2.5 - 0.15 (4 - b) >= b``, i.e. ``b = 1.9 / 0.85``.
RC_AIR_HEAT_BOUND = 1.9 / 0.85

#: Half-widths (K per step) of the additive disturbance of :func:`thermal_model`.
THERMAL_DISTURBANCE = {"T_air": 0.05, "T_wall": 0.02, "T_slab": 0.01}
#: Half-widths of the additive disturbance of :func:`mass_chain_model`.
MASS_CHAIN_DISTURBANCE = {f"{q}{i}": 0.002 for i in range(1, 5) for q in ("p", "v", "f")}


def _zoh(Ac: np.ndarray, Bc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation with one matrix exponential."""
    nx, nu = Bc.shape
    M = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((nu, nx + nu))]]) * dt)
    return M[:nx, :nx], M[:nx, nx:]


def thermal_model(dt: float = 900.0) -> LinearModel:
    """The 3-state room model: air (2 MJ/K), wall (25 MJ/K) and slab (26 MJ/K) capacities.

    Parameters
    ----------
    dt : float
        Sampling time in seconds.

    Returns
    -------
    LinearModel
        States ``T_air``, ``T_wall``, ``T_slab`` (K from the set point, each within ±3 K),
        input ``q`` (kW of heat into the air, within ±5 kW).
    """
    Ca, Cw, Cs = 2.0e3, 2.5e4, 2.6e4  # kJ/K
    Raw, Rwo, Ras = 2.0, 4.0, 1.5  # K/kW: air-wall, wall-outside, air-slab
    Ac = np.array([[-1 / (Ca * Raw) - 1 / (Ca * Ras), 1 / (Ca * Raw), 1 / (Ca * Ras)],
                   [1 / (Cw * Raw), -1 / (Cw * Raw) - 1 / (Cw * Rwo), 0.0],
                   [1 / (Cs * Ras), 0.0, -1 / (Cs * Ras)]])
    Bc = np.array([[1 / Ca], [0.0], [0.0]])
    A, B = _zoh(Ac, Bc, dt)
    return LinearModel("room-thermal", ("T_air", "T_wall", "T_slab"), ("q",), dt, A, B,
                       state_set=Box([-3.0] * 3, [3.0] * 3), input_set=Box([-5.0], [5.0]))


def mass_chain_model(dt: float = 0.1) -> LinearModel:
    """Four unit masses in a chain (springs 1 N/m, dampers 0.2 N s/m), actuator lag 0.2 s.

    Parameters
    ----------
    dt : float
        Sampling time in seconds.

    Returns
    -------
    LinearModel
        States ``p1, v1, f1, ..., p4, v4, f4`` (positions within ±1 m, velocities within
        ±2 m/s, actuator forces within ±4 N), inputs ``u1..u4`` (force commands within ±4 N).
    """
    n, k, c, tau = 4, 1.0, 0.2, 0.2
    Ac = np.zeros((3 * n, 3 * n))
    Bc = np.zeros((3 * n, n))
    for i in range(n):
        p, v, f = 3 * i, 3 * i + 1, 3 * i + 2
        Ac[p, v] = 1.0
        Ac[v, f] = 1.0
        Ac[f, f] = -1.0 / tau
        Bc[f, i] = 1.0 / tau
        for j in (i - 1, i + 1):  # neighbours (the ends are tied to the wall)
            Ac[v, p] -= k
            Ac[v, v] -= c
            if 0 <= j < n:
                Ac[v, 3 * j] += k
                Ac[v, 3 * j + 1] += c
    A, B = _zoh(Ac, Bc, dt)
    states = tuple(f"{q}{i}" for i in range(1, n + 1) for q in ("p", "v", "f"))
    lim = np.tile([1.0, 2.0, 4.0], n)
    return LinearModel("mass-chain", states, tuple(f"u{i}" for i in range(1, n + 1)), dt, A, B,
                       state_set=Box(-lim, lim), input_set=Box([-4.0] * n, [4.0] * n))


def rc_air_chain_toml(heat_bound: float = 5.0, scheme: str = "") -> str:
    """The problem file (TOML text) of the RC chain with a hidden wall and slab.

    Parameters
    ----------
    heat_bound : float
        The coarse heat bound ``|h| <= heat_bound`` as declared.
    scheme : str
        A TOML inline table for the air stage's scheme (e.g.
        ``'{ plugin = "consistency" }'``); empty: nominal.

    Returns
    -------
    str
        Detailed stage: states ``Ta, Tw, Ts`` in [18, 22], input ``q`` in [-5, 5]; the air stage
        (4 steps) keeps ``Ta``; ``exact_shift`` on the transition.
    """
    line = f"scheme = {scheme}\n" if scheme else ""
    return f"""name = "rc_thermal"
description = "Three-state RC thermal model; the coarse model keeps the air temperature"
initial = {{ Ta = 20.0, Tw = 20.0, Ts = 20.0 }}

[[stages]]
name = "detailed"
model = {{ plugin = "linear", params = {{ name = "rc3", states = ["Ta", "Tw", "Ts"], inputs = ["q"], \
dt = 1.0, A = [[0.85, 0.1, 0.05], [0.05, 0.95, 0.0], [0.02, 0.0, 0.98]], B = [[0.5], [0.0], [0.0]] }} }}
steps = 2
constraints.states = {{ Ta = [18.0, 22.0], Tw = [18.0, 22.0], Ts = [18.0, 22.0] }}
constraints.inputs = {{ q = [-5.0, 5.0] }}
cost = {{ Q = [1.0, 0.0, 0.0], R = [0.1], x_ref = {{ Ta = 21.0 }}, u_ref = [0.0] }}

[[stages]]
name = "air"
model = {{ plugin = "linear", params = {{ name = "air", states = ["Ta"], inputs = ["h"], dt = 1.0, \
A = [[1.0]], B = [[1.0]] }} }}
steps = 4
constraints.states = {{ Ta = [18.0, 22.0] }}
constraints.inputs = {{ h = [{-heat_bound!r}, {heat_bound!r}] }}
cost = {{ Q = [1.0], R = [1.0], x_ref = {{ Ta = 21.0 }}, u_ref = [0.0] }}
{line}
[[transitions]]
# z = Ta, v = the heat entering the air: 0.1 (Tw - Ta) + 0.05 (Ts - Ta) + 0.5 q
projection = {{ plugin = "linear", params = {{ Pzx = [[1.0, 0.0, 0.0]], Pzu = [[0.0]], \
Pvx = [[-0.15, 0.1, 0.05]], Pvu = [[0.5]] }} }}
exact_shift = true

[terminal]
states = {{ Ta = [18.0, 22.0] }}

[simulation]
steps = 10

[backend]
plugin = "casadi"
""".replace("\\\n", "")
