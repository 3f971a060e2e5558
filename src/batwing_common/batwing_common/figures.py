"""One way to write a figure to disk: :func:`save_figure` (the resolution of every PNG the
packages draw, and the figure closed after).

Every package that draws (analysis, sim, fit) may import batwing_common. This module imports
no matplotlib itself, so the driver, which depends on batwing_common and must never load
matplotlib (tests/test_package_dependencies.py), pays nothing for it: a figure drawn with
pyplot has loaded pyplot already, and pyplot is what forgets the figure again.
"""

from __future__ import annotations

from pathlib import Path
import sys
from typing import Any

#: dots per inch of every PNG the packages write
FIGURE_DPI = 110


def save_figure(fig: Any, path: Path | str, dpi: int = FIGURE_DPI) -> Path:
    """Write ``fig`` (a matplotlib Figure) to ``path`` at ``dpi`` and close it (also when the
    write fails: a failed figure holds no memory). Returns ``path`` as a Path."""
    out = Path(path)
    try:
        fig.savefig(out, dpi=dpi)
    finally:
        pyplot = sys.modules.get('matplotlib.pyplot')
        if pyplot is not None:
            pyplot.close(fig)
    return out
