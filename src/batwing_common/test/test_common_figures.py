"""batwing_common.figures.save_figure: the one writer of the packages' PNGs."""

from __future__ import annotations

import ast
from pathlib import Path
import struct

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from batwing_common import figures  # noqa: E402
from batwing_common.figures import FIGURE_DPI, save_figure  # noqa: E402


def _png_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels from the PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b'\x89PNG\r\n\x1a\n' and head[12:16] == b'IHDR'
    return struct.unpack('>II', head[16:24])


def test_save_figure_writes_at_the_common_dpi_and_closes_the_figure(tmp_path: Path) -> None:
    fig, ax = plt.subplots(figsize=(2.0, 1.0))
    ax.plot([0, 1], [0, 1])
    out = save_figure(fig, str(tmp_path / 'a.png'))
    assert out == tmp_path / 'a.png'
    assert _png_size(out) == (round(2.0 * FIGURE_DPI), round(1.0 * FIGURE_DPI))
    assert fig.number not in plt.get_fignums()


def test_save_figure_takes_another_dpi(tmp_path: Path) -> None:
    fig, _ = plt.subplots(figsize=(2.0, 1.0))
    out = save_figure(fig, tmp_path / 'b.png', dpi=50)
    assert _png_size(out) == (100, 50)


def test_a_failed_write_raises_and_still_closes_the_figure(tmp_path: Path) -> None:
    fig, _ = plt.subplots(figsize=(2.0, 1.0))
    with pytest.raises(FileNotFoundError):
        save_figure(fig, tmp_path / 'no such dir' / 'c.png')
    assert fig.number not in plt.get_fignums()


def test_the_module_imports_no_matplotlib() -> None:
    """batwing_common is the driver's dependency too: the driver never loads matplotlib."""
    tree = ast.parse(Path(figures.__file__).read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or '' for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [n for n in names if n.split('.')[0] == 'matplotlib'], names
