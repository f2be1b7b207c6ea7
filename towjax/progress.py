"""Progress bars on stderr: a live line on a terminal, a few plain lines elsewhere.

On a terminal the bar is redrawn in place (``\\r``); into a log or a pipe it writes a
plain line at every tenth of the work and at the end, so that logs stay readable (the
convention of :class:`tuning.optimizers.ProgressPrinter` too).
"""

import sys
from typing import TextIO


class ProgressBar:
    """``[####....]  pp.p% text`` for k of n done.

    Args:
        n: the amount of work (> 0).
        stream: text stream; None means ``sys.stderr`` (looked up at each update).
    """

    width = 30

    def __init__(self, n: int, stream: TextIO | None = None) -> None:
        self.n = max(int(n), 1)
        self.stream = stream
        self._tenth = -1  # the last tenth written off a terminal
        self._percent = -1  # the last percent drawn on a terminal

    def update(self, k: int, text: str = "") -> None:
        """Show that ``k`` of ``n`` are done (a line end once k = n)."""
        stream = sys.stderr if self.stream is None else self.stream
        k = min(max(int(k), 0), self.n)
        done = k == self.n
        filled = int(self.width * k / self.n)
        bar = f"[{'#' * filled}{'.' * (self.width - filled)}] {100 * k / self.n:5.1f}% {text}"
        if getattr(stream, "isatty", lambda: False)():
            percent = (100 * k) // self.n
            if percent == self._percent and not done:
                return  # redraw once per percent
            self._percent = percent
            stream.write("\r" + bar + ("\n" if done else ""))
        else:
            tenth = (10 * k) // self.n
            if tenth == self._tenth:
                return
            self._tenth = tenth
            stream.write(bar.rstrip() + "\n")
        stream.flush()
