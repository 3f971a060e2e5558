"""Make the package importable from the source tree when the workspace is not sourced."""

import pathlib
import sys

_PKG_ROOT = str(pathlib.Path(__file__).resolve().parents[1])
try:
    import batwing_analysis  # noqa: F401
except ImportError:
    sys.path.insert(0, _PKG_ROOT)
