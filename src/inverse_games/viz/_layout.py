"""Layout helpers: titles that fit inside their figure."""

from __future__ import annotations

import textwrap

MIN_CHARS = 16  # never wrap a title narrower than this many characters a line


def _titles(fig) -> list:
    texts = [ax.title for ax in fig.axes if ax.title.get_text()]
    suptitle = getattr(fig, "_suptitle", None)  # matplotlib keeps no public getter
    if suptitle is not None and suptitle.get_text():
        texts.append(suptitle)
    return texts


def _outside(text, renderer, figure_box, tol: float = 0.5) -> bool:
    box = text.get_window_extent(renderer)
    return (
        box.x0 < figure_box.x0 - tol or box.x1 > figure_box.x1 + tol or box.y1 > figure_box.y1 + tol
    )


def fit_titles(fig, *, rect: tuple[float, float, float, float] | None = None) -> None:
    """Lay `fig` out (`tight_layout`, within `rect` in figure fractions if given), then
    wrap every axes title and the suptitle that reaches past the figure's edges onto
    more lines, and lay out again, until they all fit. Why: `tight_layout` makes room
    above a title but cannot make a title narrower than its figure, so a long one was
    cut at both ends."""
    kwargs = {} if rect is None else {"rect": rect}
    fig.tight_layout(**kwargs)
    for _ in range(8):  # each pass shortens the overflowing lines by a fifth
        renderer = fig.canvas.get_renderer()
        over = [t for t in _titles(fig) if _outside(t, renderer, fig.bbox)]
        if not over:
            return
        for text in over:
            lines = text.get_text().split("\n")
            width = max(MIN_CHARS, int(0.8 * max(len(line) for line in lines)))
            text.set_text(textwrap.fill(" ".join(lines), width))
        fig.tight_layout(**kwargs)


def bottom_legend(fig, handles: list, *, fontsize: float = 8) -> float:
    """A figure legend centred below the panels, in as many columns as fit in the
    figure's width (one row if they all do); returns the fraction of the figure's height
    it takes, for the `rect` of `fit_titles`. Why: a row of entries wider than the
    figure was cut at both ends."""
    ncol = len(handles)
    while True:
        legend = fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=fontsize)
        box = legend.get_window_extent(fig.canvas.get_renderer())
        if box.width <= fig.bbox.width or ncol == 1:
            return box.height / fig.bbox.height + 0.01
        legend.remove()
        ncol -= 1
