"""Figure helpers shared by every PNG masterhelper writes (run plots, the adaptive
estimate): stacked time-axis columns, captions, log scaling, PNG rendering.

Figures are built with matplotlib's object-oriented API on the Agg canvas (no
pyplot, no display, no global state).
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

#: Resolution of the written PNGs [dots per inch].
DPI = 110
#: A positive series spanning more than this ratio is drawn on a log axis.
LOG_RANGE = 100.0
#: A log axis shows at most this many decades below the series' maximum.
LOG_DECADES = 4

WIDTH = 9.0  # [in]
ROW_HEIGHT = 1.9  # [in] per subplot row
HEAD_HEIGHT = 1.3  # [in] for the title and the legend


def column(rows: int, width: float = WIDTH, row_height: float = ROW_HEIGHT):
    """A figure with ``rows`` stacked axes sharing the time axis."""
    fig = Figure(figsize=(width, HEAD_HEIGHT + row_height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)



def finish_time_axis(axes, t: np.ndarray) -> None:
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    set_time_limits(axes, t)



def set_time_limits(axes, t: np.ndarray) -> None:
    if len(t) > 1 and t[-1] > t[0]:
        for ax in axes:
            ax.set_xlim(t[0], t[-1])



def note(ax, text: str) -> None:
    """A small caption at the axes' top right, outside the data."""
    ax.set_title(text, loc="right", fontsize=8, color="0.25")



def heading(ax, text: str) -> None:
    """What an axes shows, at its top left."""
    ax.set_title(text, loc="left", fontsize=10)



def auto_scale(ax, *series: np.ndarray, force_log: bool = False) -> None:
    """A log y axis if the positive values span more than :data:`LOG_RANGE`
    (or always, with ``force_log``).

    Zeros and negatives are masked on the log axis; a series with no positive
    value keeps the linear axis.
    """
    values = np.concatenate([np.asarray(s, float).ravel() for s in series]) if series else []
    positive = values[np.isfinite(values) & (values > 0)] if len(values) else values
    if len(positive) == 0:
        return
    top, low = float(positive.max()), float(positive.min())
    if top / low <= LOG_RANGE and not force_log:
        return
    ax.set_yscale("log", nonpositive="mask")
    ax.set_ylim(max(low, top * 10.0**-LOG_DECADES) / 1.5, top * 3.0)



def titled(head: str, what: str) -> str:
    return f"{head}\n{what}" if head else what


def png_bytes(fig: Figure) -> bytes:
    """``fig`` rendered as a PNG at :data:`DPI`."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()
