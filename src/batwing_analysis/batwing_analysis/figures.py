"""The figures batwing-analyze writes: one registry, in page order.

Each figure is a :class:`Figure`: its name, the PNG's file name, the report page's caption, a
function ``draw(result, path)`` that draws it from the typed
:class:`~batwing_analysis.result.AnalysisResult` and saves it to ``path``
(``batwing_common.figures.save_figure``), and ``applies(result)``, whether the result has what
it draws (a section, a tip path, a twin to compare with). :func:`write_figures` writes every
registered figure that applies, analysis.json lists the files, and the page
(:mod:`batwing_analysis.html_report`) shows them with :func:`captions`. A new figure is one
:func:`figure`-decorated function here (or, from outside, one entry in :data:`FIGURES`).

No matplotlib at import (html_report reads the captions): the drawing code (report.py) is
imported when a figure is drawn.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from batwing_analysis.result import AnalysisResult

Draw = Callable[['AnalysisResult', Path], object]
Applies = Callable[['AnalysisResult'], bool]


def _always(result: AnalysisResult) -> bool:
    return True


@dataclass(frozen=True)
class Figure:
    name: str
    filename: str
    caption: str
    draw: Draw
    applies: Applies = _always


#: the registered figures by name, in page order
FIGURES: dict[str, Figure] = {}


def figure(name: str, filename: str, caption: str, applies: Applies = _always
           ) -> Callable[[Draw], Draw]:
    """Register the decorated ``draw(result, path)`` as figure ``name``; ValueError if the
    name or the file name is taken."""
    def register(draw: Draw) -> Draw:
        add(Figure(name, filename, caption, draw, applies))
        return draw
    return register


def add(fig: Figure) -> None:
    """Register ``fig``; ValueError if its name or file name is taken."""
    if fig.name in FIGURES:
        raise ValueError(f"figure name '{fig.name}' is registered already")
    taken = [f.name for f in FIGURES.values() if f.filename == fig.filename]
    if taken:
        raise ValueError(f"figure file '{fig.filename}' of '{fig.name}' is written by "
                         f"'{taken[0]}' already")
    FIGURES[fig.name] = fig


def captions() -> list[tuple[str, str]]:
    """(file name, caption) of every registered figure, in page order."""
    return [(f.filename, f.caption) for f in FIGURES.values()]


def write_figures(out_dir: Path, result: AnalysisResult) -> list[Path]:
    """Draw every registered figure that applies to ``result`` into ``out_dir``; the files
    written, in registry order."""
    written = []
    for f in FIGURES.values():
        if f.applies(result):
            path = out_dir / f.filename
            f.draw(result, path)
            written.append(path)
    return written


def _steps(result: AnalysisResult) -> list[tuple[float, float]]:
    from batwing_analysis.report import frequency_steps
    return frequency_steps(result.flap_commands, result.t0())


@figure('lowpass_timeseries', 'lowpass_timeseries.png',
        'Low-pass time series of both motors, rig and twin')
def _lowpass_timeseries(result: AnalysisResult, path: Path) -> None:
    from batwing_analysis.report import timeseries_figure
    timeseries_figure(path, result.currents(), f'{result.title}: motor currents')


@figure('settling', 'settling.png', 'Settling after each frequency step')
def _settling(result: AnalysisResult, path: Path) -> None:
    from batwing_analysis.report import settling_figure
    settling_figure(path, result.currents(), _steps(result))


@figure('peak_envelope', 'peak_envelope.png',
        'Peak envelope over the run (one point per stroke per cycle)')
def _peak_envelope(result: AnalysisResult, path: Path) -> None:
    from batwing_analysis.report import envelope_figure
    envelope_figure(path, result.signals, _steps(result), result.t0())


@figure('return_map', 'return_map.png',
        "Return maps of each stroke's peaks (first half light, second dark)")
def _return_map(result: AnalysisResult, path: Path) -> None:
    from batwing_analysis.report import return_map_figure
    return_map_figure(path, {n: (s.stroke_values(), s.unit) for n, s in result.signals.items()})


def _has_section(result: AnalysisResult) -> bool:
    from batwing_analysis.strokes import SECTION
    return any(SECTION in s.maps for s in result.signals.values())


@figure('section_map', 'section_map.png', 'Stroboscopic section', applies=_has_section)
def _section_map(result: AnalysisResult, path: Path) -> None:
    from batwing_analysis.report import return_map_figure
    from batwing_analysis.strokes import SECTION
    return_map_figure(
        path, {n: ({SECTION: s.maps[SECTION].value}, s.unit) for n, s in result.signals.items()
               if SECTION in s.maps},
        f'stroboscopic section: value at flap phase '
        f'{result.config.section_phase_rad:g} rad, once per cycle')


@figure('tip_path', 'tip_path.png', 'Twin hand-tip path',
        applies=lambda r: r.tip is not None and len(r.tip) > 1)
def _tip_path(result: AnalysisResult, path: Path) -> None:
    from batwing_analysis.report import tip_path_figure
    assert result.tip is not None
    tip_path_figure(path, result.tip)


@figure('rig_vs_twin', 'rig_vs_twin.png',
        'Rig against twin over the last cycles; lag and ratio per cycle',
        applies=lambda r: bool(r.comparisons))
def _rig_vs_twin(result: AnalysisResult, path: Path) -> None:
    from batwing_analysis.report import overlay_figure
    f_last = next((f for _, f in reversed(_steps(result)) if math.isfinite(f) and f > 0), None)
    seconds = 4.0 / f_last if f_last else 3.0     # the last four cycles
    overlay_figure(path, result.series(), result.comparisons, seconds)
