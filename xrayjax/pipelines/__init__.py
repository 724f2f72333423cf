"""Assemblies of the packages for one experiment, configured by recipes."""

from ._paper_references import (
    PAPER_ALPHAS_DEG as PAPER_ALPHAS_DEG,
    PAPER_BETAS_DEG as PAPER_BETAS_DEG,
    PAPER_GAMMAS_DEG as PAPER_GAMMAS_DEG,
    paper_poses as paper_poses,
    paper_poses_skipped as paper_poses_skipped,
    paper_reference_poses as paper_reference_poses,
    paper_view_state as paper_view_state,
)
