"""metrics.csv: one row every `metrics_interval` frames, plus a row at each periodic evaluation,
checkpoint and stop (`muscoord.bookkeeping`), appended and flushed as it comes.

A kill in the middle of an append can leave a torn last row (a line without its end, missing
fields, a frames value that is not a number). `truncate_after`, called on resume, keeps only
whole rows with an integer frames value that rises from row to row, up to the checkpoint's
frame, rewrites the file atomically, and says in the log what it dropped.
"""

from __future__ import annotations

import csv
import io
import logging
import os
from pathlib import Path

log = logging.getLogger("muscoord.metrics")


class MetricsFile:
    """metrics.csv with the given columns (the first is `frames`)."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), list(columns)

    def read_rows(self) -> tuple[list[dict], list[str]]:
        """(whole rows as dicts, a note per line that is not one), in file order."""
        text = self.path.read_bytes().decode("utf-8", errors="replace")
        lines = text.splitlines(keepends=True)
        if not lines:
            return [], []
        torn_end = not lines[-1].endswith(("\n", "\r"))
        header = next(csv.reader([lines[0]]), [])
        rows, dropped, last = [], [], None
        if header != self.columns:
            dropped.append("line 1: a header that is not this run's columns")
        for number, line in enumerate(lines[1:], start=2):
            fields = next(csv.reader(io.StringIO(line)), [])
            where = f"line {number}"
            if number == len(lines) and torn_end:
                dropped.append(f"{where}: cut off before its end")
            elif len(fields) != len(header):
                dropped.append(f"{where}: {len(fields)} fields, not {len(header)}")
            else:
                row = dict(zip(header, fields))
                try:
                    frames = int(row.get("frames", ""))
                except ValueError:
                    dropped.append(f"{where}: frames {row.get('frames')!r} is not a whole number")
                    continue
                if last is not None and frames <= last:
                    dropped.append(f"{where}: frames {frames} does not follow {last}")
                    continue
                rows.append(row)
                last = frames
        return rows, dropped

    def truncate_after(self, frames: int) -> None:
        """Keep the whole rows up to `frames` (the checkpoint a resume starts from)."""
        if not self.path.exists():
            return
        rows, dropped = self.read_rows()
        if dropped:
            log.warning("%s: dropped %d line(s) that are not whole rows (a kill while writing?): %s",
                        self.path, len(dropped), "; ".join(dropped))
        self._rewrite([r for r in rows if int(r["frames"]) <= frames])

    def _rewrite(self, rows) -> None:
        tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.columns, extrasaction="ignore")
            writer.writeheader()
            writer.writerows({k: r.get(k, "") for k in self.columns} for r in rows)
        os.replace(tmp, self.path)

    def append(self, row: dict) -> None:
        new = not self.path.exists()
        with self.path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.columns)
            if new:
                writer.writeheader()
            writer.writerow({k: row.get(k, "") for k in self.columns})
