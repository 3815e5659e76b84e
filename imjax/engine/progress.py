"""Progress line for long runs: trials done, rate, ETA (printed at segment boundaries only)."""

from __future__ import annotations

import sys
import time


def _fmt_time(s: float) -> str:
    s = int(max(s, 0))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m{sec:02d}s" if h else f"{m}m{sec:02d}s"


class Progress:
    """Reports segments done with trials per replication, replication-trials per second and ETA."""

    def __init__(self, name: str, n_segments: int, trials_per_segment: int, n_replications: int,
                 start_segment: int = 0, enabled: bool = True, stream=None, min_interval: float = 2.0):
        self.name, self.n_segments, self.tps, self.n_reps = name, n_segments, trials_per_segment, n_replications
        self.start_segment = start_segment
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.last = -1e9
        self.min_interval = min_interval

    def update(self, segments_done: int, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.last < self.min_interval and segments_done < self.n_segments:
            return
        self.last = now
        elapsed = now - self.t0
        new = segments_done - self.start_segment
        rate = new * self.tps * self.n_reps / elapsed if elapsed > 0 else 0.0
        eta = (self.n_segments - segments_done) * elapsed / new if new > 0 else float("nan")
        trials = segments_done * self.tps
        total = self.n_segments * self.tps
        eta_s = _fmt_time(eta) if eta == eta else "?"
        print(f"[{self.name}] segment {segments_done}/{self.n_segments} | trials {trials:,}/{total:,} per "
              f"replication ({100 * trials / total:.1f}%) | {rate:,.0f} replication-trials/s | "
              f"elapsed {_fmt_time(elapsed)} | ETA {eta_s}", file=self.stream, flush=True)
