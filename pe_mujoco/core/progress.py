"""Progress bars that stay quiet when asked to or when the output is not a terminal."""
from __future__ import annotations

import sys

from tqdm.auto import tqdm


def progress_bar(iterable, *, desc: str, quiet: bool = False, total: int | None = None):
    disable = quiet or not sys.stderr.isatty()
    return tqdm(iterable, desc=desc, total=total, disable=disable, leave=False, dynamic_ncols=True)
