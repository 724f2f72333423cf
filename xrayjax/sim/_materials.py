"""Materials and their linear attenuation coefficients (xraylib), tabulated over energy."""

import functools

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

# name: (list of (formula, mass fraction), density in g/cm^3)
_MATERIALS: dict[str, tuple[tuple[tuple[str, float], ...], float]] = {
    "steel": ((("Fe", 0.98), ("Cr", 0.01), ("C", 0.01)), 7.85),
    "aluminium": ((("Al", 1.0),), 2.70),
    "copper": ((("Cu", 1.0),), 8.96),
    "brass": ((("Cu", 0.65), ("Zn", 0.35)), 8.50),
    "cupronickel": ((("Cu", 0.75), ("Ni", 0.25)), 8.90),
    "lead": ((("Pb", 1.0),), 11.34),
    "glass": ((("SiO2", 0.75), ("Na2O", 0.15), ("CaO", 0.10)), 2.50),
    "water": ((("H2O", 1.0),), 1.00),
    "pmma": ((("C5H8O2", 1.0),), 1.18),
    "polyethylene": ((("C2H4", 1.0),), 0.94),
    "polycarbonate": ((("C16H14O3", 1.0),), 1.20),
    "pvc": ((("C2H3Cl", 1.0),), 1.38),
    "nylon": ((("C6H11NO", 1.0),), 1.14),
    "polyester": ((("C10H8O4", 1.0),), 1.38),
    "cellulose": ((("C6H10O5", 1.0),), 1.50),
    "fr4": ((("SiO2", 0.55), ("C18H20O3", 0.45)), 1.85),
    "silicon": ((("Si", 1.0),), 2.33),
}

MATERIALS: tuple[str, ...] = tuple(_MATERIALS)
"""Names of the materials known to the twin, in the order of their indices."""

# Energies of the attenuation table, keV (log-spaced).
_ENERGIES_KEV = np.geomspace(10.0, 200.0, 96)


@functools.cache
def _mu_table_numpy() -> np.ndarray:
    import xraylib

    table = np.zeros((len(_MATERIALS), _ENERGIES_KEV.size))
    for i, (parts, density) in enumerate(_MATERIALS.values()):
        for j, energy in enumerate(_ENERGIES_KEV):
            mass = sum(w * xraylib.CS_Total_CP(f, float(energy)) for f, w in parts)  # cm^2/g
            table[i, j] = mass * density / 10.0  # 1/mm
    return table


def material_index(name: str) -> int:
    """The index of material `name` in `MATERIALS`; a clear error for an unknown name."""
    try:
        return MATERIALS.index(name)
    except ValueError:
        raise ValueError(
            f"material: unknown material {name!r}; expected one of {', '.join(MATERIALS)}"
        ) from None


def mu_table(energy_kev: Float[ArrayLike, ""]) -> Float[Array, " n_materials"]:
    """Linear attenuation coefficients (1/mm) of every material at `energy_kev`.

    Total attenuation including coherent scattering (xraylib `CS_Total_CP`) times density,
    interpolated log-log in energy, so it is differentiable with respect to the energy.

    **Arguments:**

    - `energy_kev`: effective photon energy in keV, within [10, 200].

    **Returns:** `(len(MATERIALS),)` coefficients in 1/mm, ordered as `MATERIALS`.
    """
    energy = jnp.asarray(energy_kev)
    dtype = energy.dtype if jnp.issubdtype(energy.dtype, jnp.floating) else jnp.result_type(float)
    log_grid = np.log(_ENERGIES_KEV)
    start, step = float(log_grid[0]), float(log_grid[1] - log_grid[0])
    position = (jnp.log(energy.astype(dtype)) - start) / step
    position = jnp.clip(position, 0.0, log_grid.size - 1.0)
    below = jnp.clip(jnp.floor(position), 0, log_grid.size - 2).astype(jnp.int32)
    weight = position - below.astype(dtype)
    log_mu = jnp.asarray(np.log(_mu_table_numpy()), dtype)
    low = jnp.take(log_mu, below, axis=1)
    high = jnp.take(log_mu, below + 1, axis=1)
    return jnp.exp(low + weight * (high - low))


def material_mu(name: str, energy_kev: float) -> float:
    """Linear attenuation coefficient (1/mm) of material `name` at `energy_kev` (NumPy, float).

    **Arguments:**

    - `name`: one of `MATERIALS`.
    - `energy_kev`: photon energy in keV within [10, 200].

    **Returns:** mu in 1/mm.
    """
    index = material_index(name)
    if not 10.0 <= float(energy_kev) <= 200.0:
        raise ValueError(f"energy_kev: expected a value in [10, 200] keV, got {energy_kev}")
    return float(
        np.exp(
            np.interp(np.log(energy_kev), np.log(_ENERGIES_KEV), np.log(_mu_table_numpy()[index]))
        )
    )


def _mu_of(material: Int[Array, " n"], energy_kev) -> Float[Array, " n"]:
    return mu_table(energy_kev)[material]
