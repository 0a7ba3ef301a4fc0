"""Matplotlib figures as PNG bytes, for reports written atomically.

Here, at the bottom floor, so that training (a policy's own report), the run
reports and the labs all draw the same way without importing one another.
"""

from __future__ import annotations

import io
from typing import Any

__all__ = ["figure_png"]


def figure_png(fig: Any) -> bytes:
    """Render a matplotlib figure to PNG bytes and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()
