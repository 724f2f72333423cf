"""Matplotlib figures: the views of an inspection with detections and ground truth, and the
Q matrix."""

from ._ablation import discount_ablation_figure as discount_ablation_figure
from ._figures import plot_inspection as plot_inspection, plot_q_matrix as plot_q_matrix
from ._inspection_views import inspection_views_figure as inspection_views_figure
