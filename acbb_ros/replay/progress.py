"""A one-line terminal progress bar for long replays."""

from __future__ import annotations

import sys
import time

#: The progress bar appears only once a bag has run this long [s]: short
#: bags finish before a bar would be readable.
PROGRESS_DELAY_S = 1.0
#: Redraw the bar at most this often [s].
PROGRESS_REDRAW_S = 0.2


# --------------------------------------------------------------------------
# Progress on stderr


class ProgressBar:
    """A one-line progress bar on a terminal: ``label [#####-----]  45 %``; silent elsewhere."""

    def __init__(self, label, stream=None, enabled=None, width=30):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.label, self.width = label, width
        self.started = time.monotonic()
        self._drawn_at = 0.0
        self._shown = False

    def update(self, fraction, note=''):
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.started < PROGRESS_DELAY_S or now - self._drawn_at < PROGRESS_REDRAW_S:
            return
        self._drawn_at = now
        fraction = min(max(fraction, 0.0), 1.0)
        filled = int(round(fraction * self.width))
        self.stream.write(
            f'\r{self.label} [{"#" * filled}{"-" * (self.width - filled)}] '
            f'{fraction * 100:3.0f} % {note}\033[K'
        )
        self.stream.flush()
        self._shown = True

    def close(self):
        if self._shown:
            self.stream.write('\r\033[K')
            self.stream.flush()
