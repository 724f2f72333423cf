"""The paper's formulation of the next-best-view problem: its pose states, the stage angle
of each state's group (PAPER.md: D1 = 120, DE1 = 150, GP = 180, DE2 = 210, D2 = 240 degrees,
our derivation from Tables 1 and 2), and the state of any orientation about the stage axis."""

import math

PAPER_STATES = ("DE1", "D1", "DE2", "D2", "ND", "GP")
"""The states in the order of the paper's Table 1 (rows and columns)."""

PAPER_GAMMA_DEG = {"D1": 120.0, "DE1": 150.0, "GP": 180.0, "DE2": 210.0, "D2": 240.0}
"""The rotation gamma about the stage axis (degrees) of each state's group of reference poses."""


def fold_gamma(gamma_deg: float) -> float:
    """The rotation about the stage axis folded into the main half-turn [90, 270) degrees:
    a plate seen from its back (gamma + 180) is the mirror image of its front, one of the
    paper's replicas of the main quadrant."""
    gamma_deg = float(gamma_deg)
    if not math.isfinite(gamma_deg):
        raise ValueError(f"gamma_deg: expected a finite angle in degrees, got {gamma_deg}")
    return (gamma_deg - 90.0) % 180.0 + 90.0


def paper_state_of_gamma(gamma_deg: float) -> str:
    """The state of the group whose gamma (`PAPER_GAMMA_DEG`) is nearest to the folded
    rotation `fold_gamma(gamma_deg)`: GP within 15 degrees of face-on (180), DE1 / DE2 at
    135-165 / 195-225, D1 / D2 beyond (towards edge-on at 90 / 270)."""
    g = fold_gamma(gamma_deg)
    return min(PAPER_GAMMA_DEG, key=lambda s: (abs(PAPER_GAMMA_DEG[s] - g), PAPER_GAMMA_DEG[s]))
