"""Redraw only what follows the current frame, over a saved image of the rest of a figure."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


class FrameBlitter:
    """Blitting for a Qt matplotlib canvas whose frame marker moves with napari's slider.

    Parameters
    ----------
    canvas : FigureCanvasQTAgg
        The canvas; its figure's full draws are watched to save the background.
    artists : callable
        ``artists()`` gives the artists that follow the frame (None entries skipped).
    """

    def __init__(self, canvas, artists: Callable[[], list]) -> None:
        self.canvas = canvas
        self._artists = artists
        self.background = None  # the figure without the frame's artists
        canvas.mpl_connect("draw_event", self._on_draw)

    def _drawn(self) -> None:
        figure = self.canvas.figure
        for artist in self._artists():
            if artist is not None:
                figure.draw_artist(artist)

    def _on_draw(self, event) -> None:
        # savefig draws on another canvas: its background is not this one's.
        if event is not None and event.canvas is not self.canvas:
            return
        self.background = self.canvas.copy_from_bbox(self.canvas.figure.bbox)
        self._drawn()

    def forget(self) -> None:
        """New axes or data: the next update is a full draw."""
        self.background = None

    def blit(self) -> None:
        """Show the frame's artists as they are now."""
        if self.background is None:
            self.canvas.draw_idle()  # the full draw blits the frame's artists too
            return
        self.canvas.restore_region(self.background)
        self._drawn()
        # Not canvas.blit(): it repaints at once, and with it the whole napari window.
        # update() paints the new buffer with the window's next paint.
        self.canvas.update()

    def save(self, path: str | Path) -> Path:
        """Write the figure, the frame's artists included; the format follows the suffix
        (.png, .svg, .pdf)."""
        path = Path(path)
        if path.suffix.lower() not in (".png", ".svg", ".pdf"):
            raise ValueError(f"{path.name}: save the figure as .png, .svg or .pdf")
        # Animated artists are left out of ordinary draws, savefig's included.
        artists = [a for a in self._artists() if a is not None]
        for artist in artists:
            artist.set_animated(False)
        try:
            self.canvas.figure.savefig(path, dpi=150)
        finally:
            for artist in artists:
                artist.set_animated(True)
            self.canvas.draw_idle()
        return path
