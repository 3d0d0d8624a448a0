"""Run visualisations: 2D overlay PNG and self-contained 3D HTML."""

from llm_handover.viz.overlay import draw_overlay
from llm_handover.viz.scene3d import write_scene_html

__all__ = ["draw_overlay", "write_scene_html"]
