"""The executor's per-frame run log: its columns, its writer and its reader.

The CSV format is defined here once: :data:`LOG_COLUMNS` names the columns in
order, :class:`CsvLog` writes them (one whole row per ``os.write``, so a killed
process leaves only whole rows) and :func:`read_log` reads them back as arrays.
Everything that reads an executor log (the twin's plots, the ``runlog`` command,
the tests) goes through :func:`read_log`.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["END_MODE", "LOG_COLUMNS", "TEXT_COLUMNS", "CsvLog", "LogError", "RunLog", "pose_cells",
           "read_log", "save_image"]

#: Columns of the per-frame CSV log.
LOG_COLUMNS = (
    "frame_id", "t", "wall_time", "latency_ms",
    "raw_x_mm", "raw_y_mm", "raw_theta",
    "x_mm", "y_mm", "theta",
    "goal_index", "goal_x_mm", "goal_y_mm", "s", "s_ratio", "v", "v_t",
    "mode", "command", "frequency_hz", "output_on", "quality", "search", "foot_distance_mm",
)

#: Columns that hold text; every other column is a number (empty cell: NaN).
TEXT_COLUMNS = ("mode", "command", "search")

#: ``mode`` of the row that ends a run (its ``command`` says why and whether the output
#: was read back OFF; its ``output_on`` is 0 only when it was).
END_MODE = "END"


class LogError(OSError):
    """A row could not be written whole (for instance: the disk is full)."""


class CsvLog:
    """Append-only CSV log, header first, one ``os.write`` per formatted row.

    A row is written whole or not at all: when the write fails or is short (a full
    disk), the file is cut back to the end of the previous row and :class:`LogError`
    is raised, so a reader never sees a torn row.
    """

    def __init__(self, path: Path | None, fsync: bool) -> None:
        self.path = path
        self.fsync = fsync
        self._fd: int | None = None

    def open(self) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self._emit(LOG_COLUMNS)

    def write(self, row: dict[str, Any]) -> None:
        if self._fd is not None:
            self._emit([_cell(row.get(c)) for c in LOG_COLUMNS])

    def _emit(self, cells: Sequence[Any]) -> None:
        assert self._fd is not None
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(cells)
        data = buf.getvalue().encode("utf-8")
        end = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            written = os.write(self._fd, data)
            if written != len(data):
                raise OSError(f"only {written} of {len(data)} bytes written")
            if self.fsync:
                os.fsync(self._fd)
        except OSError as exc:
            with contextlib.suppress(OSError):  # nothing more can be done
                os.ftruncate(self._fd, end)
            raise LogError(f"log {str(self.path)!r}: a row could not be written ({exc}); "
                           "the log ends at the last whole row") from None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def save_image(path: Path, image: NDArray[Any]) -> bool:
    """Save a frame as an image file beside the log; False (and no exception) on failure."""
    import cv2

    try:
        return bool(cv2.imwrite(str(path), image))
    except (cv2.error, OSError):
        return False


def pose_cells(raw: NDArray[np.float64] | None, pose: NDArray[np.float64] | None
               ) -> dict[str, float]:
    """The six pose cells of a row: the tracked (``raw_*``) and the used pose, x and y in
    mm and θ in rad, NaN (an empty cell) where there is none."""
    cells = {}
    for prefix, value in (("raw_", raw), ("", pose)):
        for i, name in enumerate(("x_mm", "y_mm", "theta")):
            cells[prefix + name] = math.nan if value is None else float(value[i])
    return cells


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


@dataclass(frozen=True)
class RunLog:
    """An executor log read back: one array per column of :data:`LOG_COLUMNS`.

    Attributes
    ----------
    path : Path
    columns : dict of str to ndarray
        One entry per frame: floats (NaN where the cell is empty) or, for
        :data:`TEXT_COLUMNS`, strings.
    end : dict of str to str, optional
        The row that ends the run (``command``: the reason and the output's final
        state; ``output_on``: ``"0"`` when OFF was confirmed), None if the run did not
        end cleanly (a killed process).
    """

    path: Path
    columns: dict[str, NDArray[Any]]
    end: dict[str, str] | None = None

    @property
    def output_confirmed_off(self) -> bool:
        """Whether the log's end row says the output was read back OFF."""
        return self.end is not None and self.end["output_on"] == "0"

    def __getitem__(self, name: str) -> NDArray[Any]:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"{name!r} is not a column of an executor log; columns: "
                           f"{', '.join(LOG_COLUMNS)}") from None

    @property
    def frames(self) -> int:
        """Number of logged frames (rows)."""
        return len(self.columns["frame_id"])

    @property
    def goals_mm(self) -> NDArray[np.float64]:
        """The goals ``(x, y)`` in mm, in the order they were pursued (shape ``(k, 2)``)."""
        goals: dict[int, tuple[float, float]] = {}
        for k, x, y in zip(self["goal_index"], self["goal_x_mm"], self["goal_y_mm"],
                           strict=True):
            if not math.isnan(k):
                goals.setdefault(int(k), (float(x), float(y)))
        return np.array([goals[k] for k in sorted(goals)], dtype=float).reshape(-1, 2)


def read_log(path: str | Path) -> RunLog:
    """Read an executor log written by :class:`CsvLog`.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    RunLog
        Possibly without rows (a run that ended before its first frame).

    Raises
    ------
    ValueError
        The header is not :data:`LOG_COLUMNS`, or a row has the wrong number of cells
        or a number column holds text.
    OSError
        The file cannot be read.
    """
    path = Path(path)
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows or tuple(rows[0]) != LOG_COLUMNS:
        found = ", ".join(rows[0]) if rows else "an empty file"
        raise ValueError(f"{str(path)!r} is not an executor log: its header is {found}, "
                         f"expected {', '.join(LOG_COLUMNS)}")
    body = rows[1:]
    for line, row in enumerate(body, 2):
        if len(row) != len(LOG_COLUMNS):
            raise ValueError(f"{str(path)!r} line {line}: {len(row)} cells, expected "
                             f"{len(LOG_COLUMNS)}")
    mode = LOG_COLUMNS.index("mode")
    end = None
    if body and body[-1][mode] == END_MODE:
        end = dict(zip(LOG_COLUMNS, body.pop(), strict=True))
    columns: dict[str, NDArray[Any]] = {}
    for j, name in enumerate(LOG_COLUMNS):
        cells = [row[j] for row in body]
        if name in TEXT_COLUMNS:
            columns[name] = np.array(cells, dtype=str)
            continue
        try:
            columns[name] = np.array([float(c) if c else math.nan for c in cells], dtype=float)
        except ValueError:
            raise ValueError(f"{str(path)!r}: column {name!r} must hold numbers") from None
    return RunLog(path, columns, end)
