"""Active vision: the pose state diagram, Q-learning of the next best view (value iteration
and sampled Q-learning in JAX), the inspection loop of the paper's Fig. 2, and multi-view
false-alarm elimination with the epipolar (eq. 5) and trifocal (eq. 6) constraints."""

from ._diagram import (
    ACTIONS_DEG as ACTIONS_DEG,
    STATES as STATES,
    StateDiagram as StateDiagram,
    state_diagram as state_diagram,
    transition_counts as transition_counts,
)
from ._elimination import (
    Consistency as Consistency,
    multiview_consistency as multiview_consistency,
    pad_detections as pad_detections,
    pairwise_epipolar_distances as pairwise_epipolar_distances,
    triple_trifocal_distances as triple_trifocal_distances,
)
from ._inspection import (
    STRATEGIES as STRATEGIES,
    InspectionConfig as InspectionConfig,
    InspectionResult as InspectionResult,
    InspectionStep as InspectionStep,
    inspect as inspect,
)
from ._loop import (
    PaperInspection as PaperInspection,
    PaperLoopConfig as PaperLoopConfig,
    PaperStep as PaperStep,
    ViewDetections as ViewDetections,
    paper_inspect as paper_inspect,
    spread_position as spread_position,
)
from ._paper import (
    PAPER_EDGES as PAPER_EDGES,
    PAPER_GAMMA_DEG as PAPER_GAMMA_DEG,
    PAPER_STATES as PAPER_STATES,
    PAPER_TABLE1 as PAPER_TABLE1,
    PAPER_TABLE2 as PAPER_TABLE2,
    discount_ablation as discount_ablation,
    fold_gamma as fold_gamma,
    paper_mdp as paper_mdp,
    paper_policy as paper_policy,
    paper_q as paper_q,
    paper_reward_matrix as paper_reward_matrix,
    paper_rotation as paper_rotation,
    paper_rotations_ranked as paper_rotations_ranked,
    paper_route as paper_route,
    paper_state_of_gamma as paper_state_of_gamma,
)
from ._qlearning import (
    QResult as QResult,
    bellman_update as bellman_update,
    graph_mdp as graph_mdp,
    greedy_policy as greedy_policy,
    normalized_q as normalized_q,
    q_learning as q_learning,
    value_iteration as value_iteration,
)
