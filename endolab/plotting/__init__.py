"""Figures and 3-D scenes: matplotlib style, save functions with provenance, pyvista scenes.

Plotting draws what it is given and never computes results (DESIGN.md section 2).

- :mod:`.style` — :func:`use_style`, :func:`style`: one colour-blind-safe matplotlib style.
- :mod:`.save` — :func:`save_figure`, :func:`save_table`, :func:`save_scene`: the only way results
  reach ``figures/``, each with a JSON provenance sidecar.
- :mod:`.images` — :func:`plot_image`, :func:`plot_detection`, :func:`plot_distortion`.
- :mod:`.scene` — :class:`Scene`: frames, tools, tracker volume, boards, endoscopes in 3-D (pyvista,
  imported only when first used).
- :mod:`.guidance` — a guided acquisition's error history and poses in 3-D; :mod:`.guided_live` —
  :class:`~endolab.plotting.guided_live.LiveGuidanceView`, the live display of a guided session.
- :mod:`.display` — :func:`off_screen`: whether scenes render off-screen in this process, and the
  quiet headless VTK window.
"""

from __future__ import annotations

from .images import plot_detection, plot_distortion, plot_image
from .save import check_name, save_figure, save_scene, save_table, table_to_csv, table_to_markdown
from .style import OKABE_ITO, STYLE, style, use_style

__all__ = [
    "OKABE_ITO",
    "STYLE",
    "style",
    "use_style",
    "check_name",
    "save_figure",
    "save_table",
    "save_scene",
    "table_to_csv",
    "table_to_markdown",
    "plot_image",
    "plot_detection",
    "plot_distortion",
    "Scene",
    "off_screen",
]


def __getattr__(name: str):
    # pyvista/VTK take about a second to import: load them only when a scene is wanted.
    if name in ("Scene", "off_screen"):
        from . import scene

        return getattr(scene, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
