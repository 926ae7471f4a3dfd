"""Reader for Vicon Nexus and Vicon Tracker CSV exports.

A Nexus export is a sequence of sections, each laid out as::

    Trajectories                      <- the section title
    100                               <- the rate line (Hz)
    ,,Robot:HipL,,,Robot:KneeL,,      <- the name row (Subject:Name, at the first column of each item)
    Frame,Sub Frame,X,Y,Z,X,Y,Z       <- the component row
    ,,mm,mm,mm,mm,mm,mm               <- the units row
    1,0,12.5,3.25,801.0,...           <- data, one row per (frame, sub frame)
                                      <- a blank (or all-separator) row ends the section

Sections are ``Trajectories`` (marker X/Y/Z), ``Segments`` and ``Joints`` (RX/RY/RZ helical
rotation and TX/TY/TZ translation), ``Model Outputs``, ``Devices`` (analog channels with sub
frames) and Vicon Tracker's ``Objects``. Sections may come in any order. Cells may be separated
by commas or semicolons (a semicolon file may use the decimal comma); the file may start with a
byte-order mark, use CRLF line ends, and pad any row with trailing separators. An empty data
cell is a gap and becomes NaN; gaps are reported per item. Every value is converted to SI from
its units row: nothing is assumed, an unknown unit is an error.

Any deviation from the layout raises :class:`ViconFormatError` naming the file, the line and
column (both 1-based) and what was expected there.
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field
from functools import cached_property
from typing import BinaryIO, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv

SECTION_TITLES: tuple[str, ...] = (
    "Trajectories",
    "Segments",
    "Joints",
    "Model Outputs",
    "Devices",
    "Objects",
)
"""Section titles the reader knows (Nexus and Tracker)."""

# Scale factor to SI and the SI unit name, per unit spelling found in exports.
_UNITS: dict[str, tuple[float, str]] = {
    "": (1.0, ""),
    "mm": (1e-3, "m"),
    "cm": (1e-2, "m"),
    "m": (1.0, "m"),
    "deg": (math.pi / 180.0, "rad"),
    "rad": (1.0, "rad"),
    "mm/s": (1e-3, "m/s"),
    "m/s": (1.0, "m/s"),
    "deg/s": (math.pi / 180.0, "rad/s"),
    "rad/s": (1.0, "rad/s"),
    "mm/s^2": (1e-3, "m/s^2"),
    "mm/s\u00b2": (1e-3, "m/s^2"),
    "m/s^2": (1.0, "m/s^2"),
    "m/s\u00b2": (1.0, "m/s^2"),
    "deg/s^2": (math.pi / 180.0, "rad/s^2"),
    "deg/s\u00b2": (math.pi / 180.0, "rad/s^2"),
    "rad/s^2": (1.0, "rad/s^2"),
    "rad/s\u00b2": (1.0, "rad/s^2"),
    "N": (1.0, "N"),
    "kN": (1e3, "N"),
    "N.mm": (1e-3, "N.m"),
    "Nmm": (1e-3, "N.m"),
    "N.m": (1.0, "N.m"),
    "Nm": (1.0, "N.m"),
    "Nmm/kg": (1e-3, "N.m/kg"),
    "Nm/kg": (1.0, "N.m/kg"),
    "N/kg": (1.0, "N/kg"),
    "W": (1.0, "W"),
    "W/kg": (1.0, "W/kg"),
    "V": (1.0, "V"),
    "mV": (1e-3, "V"),
    "s": (1.0, "s"),
    "ms": (1e-3, "s"),
}

# Vicon Tracker writes "Global Angle <object>" over the rotation columns and
# "Global Position <object>" over the translation columns of the same object.
_TRACKER_PREFIXES: tuple[str, ...] = ("Global Angle ", "Global Position ")


class ViconFormatError(ValueError):
    """A Vicon CSV file does not have the expected layout.

    Attributes ``path``, ``line`` and ``column`` (1-based, ``None`` where not applicable)
    locate the problem; the message says what was expected.
    """

    def __init__(self, path: str, line: int | None, column: int | None, message: str) -> None:
        self.path = path
        self.line = line
        self.column = column
        where = path
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column}"
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class Channel:
    """One named item of a section: a marker, a segment, a model output or a device.

    ``columns`` index the columns of :attr:`Section.values` (not the file's columns);
    ``file_column`` is the 1-based column of the item's first cell in the file.
    """

    name: str
    subject: str | None
    label: str
    components: tuple[str, ...]
    units: tuple[str, ...]
    source_units: tuple[str, ...]
    columns: tuple[int, ...]
    file_column: int


@dataclass(frozen=True)
class GapReport:
    """The gaps of one channel: frames where any of its components is missing.

    ``runs`` are inclusive (first_frame, last_frame) ranges of Vicon frame numbers.
    """

    channel: str
    missing: int
    total: int
    runs: tuple[tuple[int, int], ...]

    @property
    def empty(self) -> bool:
        """True when the channel has no value at all (a column empty throughout)."""
        return self.missing == self.total


@dataclass
class Section:
    """One section of an export, values in SI units.

    ``frame`` and ``sub_frame`` are the first two columns; ``values`` holds every other data
    column (NaN for gaps); ``rate`` is the rate line's value in Hz, the rate of the rows.
    """

    title: str
    rate: float
    frame: np.ndarray
    sub_frame: np.ndarray
    values: np.ndarray
    channels: dict[str, Channel]
    line: int
    path: str = "<text>"
    _labels: dict[str, list[str]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for name, ch in self.channels.items():
            self._labels.setdefault(ch.label, []).append(name)

    @property
    def n_rows(self) -> int:
        """Number of data rows."""
        return int(self.frame.shape[0])

    @property
    def sub_frames(self) -> int:
        """Rows per camera frame (1 except for device sections)."""
        return int(self.sub_frame.max()) + 1 if self.n_rows else 1

    @property
    def time(self) -> np.ndarray:
        """Time of each row in s, 0 at Vicon frame 1, shared by all sections of a file."""
        return ((self.frame - 1) * self.sub_frames + self.sub_frame) / self.rate

    def channel(self, name: str) -> Channel:
        """Look a channel up by full name (``Subject:Name``) or by its label if unique."""
        if name in self.channels:
            return self.channels[name]
        full = self._labels.get(name, [])
        if len(full) == 1:
            return self.channels[full[0]]
        if len(full) > 1:
            raise KeyError(f"{self.path}: {self.title}: label {name!r} is ambiguous, use one of {full}")
        raise KeyError(
            f"{self.path}: {self.title} has no channel {name!r}; it has {sorted(self.channels)}"
        )

    def get(self, name: str, components: Sequence[str] | None = None) -> np.ndarray:
        """Values of a channel, shape (n_rows, n_components), in the order asked for."""
        ch = self.channel(name)
        if components is None:
            return self.values[:, list(ch.columns)]
        cols = []
        for comp in components:
            if comp not in ch.components:
                raise KeyError(
                    f"{self.path}: {self.title}: {ch.name} has no component {comp!r}; it has {ch.components}"
                )
            cols.append(ch.columns[ch.components.index(comp)])
        return self.values[:, cols]

    def position(self, name: str) -> np.ndarray:
        """Position in m, shape (n_rows, 3): X/Y/Z of a marker or TX/TY/TZ of a segment."""
        ch = self.channel(name)
        if all(c in ch.components for c in ("X", "Y", "Z")):
            return self.get(name, ("X", "Y", "Z"))
        return self.get(name, ("TX", "TY", "TZ"))

    def rotation(self, name: str) -> np.ndarray:
        """Helical rotation vector in rad, shape (n_rows, 3): RX/RY/RZ of a segment or object."""
        return self.get(name, ("RX", "RY", "RZ"))

    @cached_property
    def missing_frames(self) -> np.ndarray:
        """Frame numbers absent between the first and the last row (holes), computed once.

        Rows are in strictly increasing (frame, sub frame) order, so a hole is a step of the
        frame number larger than 1 between two rows.
        """
        step = np.diff(self.frame)
        after = np.flatnonzero(step > 1)
        if not after.size:
            return np.empty(0, dtype=np.int64)
        return np.concatenate([np.arange(self.frame[i] + 1, self.frame[i + 1], dtype=np.int64) for i in after])

    def gaps(self) -> dict[str, GapReport]:
        """Gap report of every channel, by full name."""
        out: dict[str, GapReport] = {}
        for name, ch in self.channels.items():
            missing = np.isnan(self.values[:, list(ch.columns)]).any(axis=1)
            out[name] = GapReport(name, int(missing.sum()), self.n_rows, _runs(self.frame, missing))
        return out


@dataclass
class ViconFile:
    """A whole export: its sections by title, and the separator found.

    ``dropped_rows`` maps a section title to the line of its truncated last row, dropped
    because ``drop_truncated_last_row`` was set (a file cut off mid-write); empty otherwise.
    """

    path: str
    separator: str
    sections: dict[str, Section]
    dropped_rows: dict[str, int] = field(default_factory=dict)

    def section(self, title: str) -> Section:
        """The section with this title; KeyError naming the file and the titles present."""
        try:
            return self.sections[title]
        except KeyError:
            raise KeyError(f"{self.path} has no {title!r} section; it has {list(self.sections)}") from None

    @property
    def trajectories(self) -> Section:
        """The marker section (``Trajectories``)."""
        return self.section("Trajectories")

    def gap_summary(self) -> dict[str, dict[str, GapReport]]:
        """Gap reports of every section that has any gap, only the channels with gaps."""
        out: dict[str, dict[str, GapReport]] = {}
        for title, sec in self.sections.items():
            g = {k: v for k, v in sec.gaps().items() if v.missing}
            if g:
                out[title] = g
        return out


def _runs(frame: np.ndarray, missing: np.ndarray) -> tuple[tuple[int, int], ...]:
    """Inclusive frame ranges of the runs of True in ``missing``."""
    if not missing.any():
        return ()
    m = np.concatenate(([False], missing, [False])).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return tuple((int(frame[s]), int(frame[e])) for s, e in zip(starts, ends))


BLOCK_BYTES = 8 << 20
"""Bytes of data rows parsed per step: the reader's working memory besides the values."""

# A number as pyarrow's float parser reads it (and Python's float, minus its '_' digit groups).
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
# The words pyarrow and C's strtod read as non-finite values.
_NONFINITE = re.compile(r"[+-]?(?:nan(?:\([0-9a-z_]*\))?|inf(?:inity)?)", re.IGNORECASE)
# The start of a line that is not a data row's frame number: a possible end of the data block.
_ODD_LINE = re.compile(rb"\n[^0-9]")


def read_vicon_csv(
    path: str | os.PathLike[str],
    separator: str | None = None,
    *,
    allow_nonfinite: bool = False,
    drop_truncated_last_row: bool = False,
    block_bytes: int = BLOCK_BYTES,
) -> ViconFile:
    """Read a Vicon Nexus or Tracker CSV export.

    ``separator`` is ``","`` or ``";"``; by default it is detected from the first component row.
    ``allow_nonfinite``: read ``nan`` words (any case, signed) as gaps and ``inf``/``infinity``
    as +-inf values instead of refusing them. ``drop_truncated_last_row``: drop a short last row
    of the file (cut off mid-write) instead of refusing it; :attr:`ViconFile.dropped_rows`
    records it. ``block_bytes``: data bytes parsed per step (memory against speed).
    Raises :class:`ViconFormatError` for a malformed file and ``OSError`` if it cannot be read.
    """
    p = os.fspath(path)
    with open(p, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        return _Reader(fh, size, p, allow_nonfinite, drop_truncated_last_row, block_bytes).read(separator)


def read_vicon_text(
    text: str,
    path: str = "<text>",
    separator: str | None = None,
    *,
    allow_nonfinite: bool = False,
    drop_truncated_last_row: bool = False,
    block_bytes: int = BLOCK_BYTES,
) -> ViconFile:
    """Parse the text of a Vicon CSV export; see :func:`read_vicon_csv`."""
    raw = text.lstrip("\ufeff").encode("utf-8")
    reader = _Reader(io.BytesIO(raw), len(raw), path, allow_nonfinite, drop_truncated_last_row, block_bytes)
    return reader.read(separator)


class _Source:
    """The file as bytes: header lines one at a time, data rows a block at a time.

    ``line`` counts the lines consumed, so the next line is ``line + 1`` (1-based).
    """

    def __init__(self, fh: BinaryIO, path: str, block: int) -> None:
        self.fh, self.path, self.block = fh, path, block
        self.buf = bytearray()
        self.pos = 0
        self.eof = False
        self.line = 0
        self.read_bytes = 0
        self._fill(3)
        if self.buf.startswith(b"\xef\xbb\xbf"):
            self.pos = 3

    def _fill(self, need: int) -> None:
        """Have at least ``need`` unread bytes in the buffer, or all that is left of the file."""
        while not self.eof and len(self.buf) - self.pos < need:
            more = bytearray(max(self.block, need))
            del more[self.fh.readinto(more):]
            if more and more[-1] != 10:
                more += self.fh.readline()  # end on a line end: the data blocks then need no joining
            self.eof = not more
            self.read_bytes += len(more)
            self.buf = more if self.pos == len(self.buf) else self.buf[self.pos:] + more
            self.pos = 0

    def _line_end(self) -> int:
        """Index of the newline ending the next line (the buffer's end for a last unended line)."""
        while True:
            end = self.buf.find(b"\n", self.pos)
            if end >= 0 or self.eof:
                return end if end >= 0 else len(self.buf)
            self._fill(len(self.buf) - self.pos + self.block)

    @property
    def offset(self) -> int:
        """Offset in the file of the next unread byte."""
        return self.read_bytes - len(self.buf) + self.pos

    def at_end(self) -> bool:
        """True when every byte has been consumed."""
        self._fill(1)
        return self.pos >= len(self.buf)

    def peek(self) -> bytes | None:
        """The next line without its line end, not consumed; None at the end of the file."""
        if self.at_end():
            return None
        line = self.buf[self.pos:self._line_end()]
        return line[:-1] if line.endswith(b"\r") else line

    def next_line(self) -> bytes | None:
        """Consume and return the next line (see :meth:`peek`)."""
        line = self.peek()
        if line is not None:
            self.pos = min(self._line_end() + 1, len(self.buf))
            self.line += 1
        return line

    def head(self, limit: int = 1 << 22) -> bytes:
        """Up to ``limit`` unread bytes, not consumed (to detect the separator)."""
        self._fill(limit)
        return self.buf[self.pos:self.pos + limit]

    def block_of_rows(self) -> tuple[int, int, bool]:
        """The next whole lines, about ``block`` bytes of them, as ``buf[start:end]`` (not
        consumed); and whether they reach the end of the file."""
        self._fill(self.block)
        end = self.buf.rfind(b"\n", self.pos, self.pos + self.block) + 1
        if end == 0:  # no line end in the block: one long line, or the file's unended last line
            end = min(self._line_end() + 1, len(self.buf))
        return self.pos, end, self.eof and end == len(self.buf)

    def consume(self, nbytes: int, nlines: int) -> None:
        """Move past ``nbytes`` bytes holding ``nlines`` lines."""
        self.pos += nbytes
        self.line += nlines


class _Rows:
    """The rows of one section as they are parsed, in arrays that grow in place.

    ``ndarray.resize`` reallocates (the pages move, they are not copied), so the values are
    never held twice; the first block's bytes per row sizes the arrays for the rest of the file.
    """

    def __init__(self, width: int) -> None:
        self.n = 0
        self.frame = np.empty(0)
        self.sub = np.empty(0)
        self.values = np.empty((0, width))

    def reserve(self, rows: int) -> None:
        """Room for ``rows`` rows in all."""
        cap = self.frame.shape[0]
        if cap == 0:  # not resize: it would write zeros over all the new room
            self.frame, self.sub, self.values = np.empty(rows), np.empty(rows), np.empty((rows, self.values.shape[1]))
        elif rows > cap:
            self._resize(max(rows, int(cap * 1.25)))

    def _resize(self, cap: int) -> None:
        for arr, shape in ((self.frame, (cap,)), (self.sub, (cap,)), (self.values, (cap, self.values.shape[1]))):
            arr.resize(shape, refcheck=False)

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame, sub frame and values, trimmed to the rows read."""
        self._resize(self.n)
        return self.frame, self.sub, self.values


class _Reader:
    """One pass over a file: the header rows with the csv module, the data rows with pyarrow."""

    def __init__(self, fh: BinaryIO, size: int, path: str, allow_nonfinite: bool, drop_truncated: bool, block: int) -> None:
        if block < 1:
            raise ValueError(f"block_bytes must be positive, not {block}")
        self.src = _Source(fh, path, block)
        self.size = size
        self.path = path
        self.allow_nonfinite = allow_nonfinite
        self.drop_truncated = drop_truncated
        self.sep = ","
        self.dropped: dict[str, int] = {}

    def error(self, line: int | None, column: int | None, message: str) -> ViconFormatError:
        """A format error at this file, line and column."""
        return ViconFormatError(self.path, line, column, message)

    def read(self, separator: str | None) -> ViconFile:
        """Read every section."""
        src = self.src
        sep = separator or self._detect_separator()
        if sep not in (",", ";"):
            raise self.error(None, None, f"separator must be ',' or ';', not {sep!r}")
        self.sep = sep
        sections: dict[str, Section] = {}
        while True:
            while (line := src.peek()) is not None and self._is_blank(line):
                src.next_line()
            if line is None:
                break
            sec = self._section()
            if sec.title in sections:
                raise self.error(sec.line, 1, f"a second {sec.title!r} section; the first is at line {sections[sec.title].line}")
            sections[sec.title] = sec
        return ViconFile(path=self.path, separator=sep, sections=sections, dropped_rows=self.dropped)

    def _detect_separator(self) -> str:
        """The separator of the first component row (``Frame,Sub Frame,...``) of the first section."""
        lines = [ln for ln in self.src.head().splitlines() if ln.strip(b" \t,;")]
        if not lines:
            raise self.error(None, None, "the file is empty; expected a section title such as 'Trajectories'")
        for raw in lines[:5]:
            text = raw.decode("latin-1")
            for sep in (",", ";"):
                cells = [c.strip() for c in next(csv.reader([text], delimiter=sep), [])]
                if cells[:2] == ["Frame", "Sub Frame"]:
                    return sep
        raise self.error(None, None, "no component row ('Frame,Sub Frame,...') in the first section's header; "
                                     "this is not a Vicon CSV export")

    def _is_blank(self, line: bytes) -> bool:
        """A blank or all-separator line (it ends a data block)."""
        return not line.replace(self.sep.encode(), b"").strip()

    def _ends_block(self, line: bytes) -> bool:
        """A line that ends a data block: blank, all separators, or a section title."""
        if self._is_blank(line):
            return True
        first = line.split(self.sep.encode(), 1)[0].strip().strip(b'"').decode("latin-1")
        return first in SECTION_TITLES

    def _decode(self, raw: bytes, line: int) -> str:
        """A header line as text: UTF-8, else (older Windows exports) cp1252."""
        if b"\r" in raw:
            raise self.error(line, raw.index(b"\r") + 1, "a carriage return inside a line; lines must end with LF or CRLF")
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            text = raw.decode("cp1252", errors="replace")
            if "\ufffd" in text:
                raise self.error(line, None, f"not UTF-8 or cp1252 text ({exc})") from None
            return text

    def _header_row(self, title: str, what: str) -> tuple[list[str], int, str]:
        """The next header row's cells (csv quoting, stripped), its line number and its text."""
        raw = self.src.peek()
        line = self.src.line + 1
        if raw is None or self._is_blank(raw):
            raise self.error(line, 1, f"{title}: expected the {what}, found an empty line or the end of file")
        self.src.next_line()
        text = self._decode(raw, line)
        try:
            cells = next(csv.reader([text], delimiter=self.sep, strict=True))
        except csv.Error as exc:
            raise self.error(line, None, f"{title}: bad quoting in the {what} ({exc})") from None
        return [c.strip() for c in cells], line, text.strip()[:60]

    def _section(self) -> Section:
        """Read the section whose title is the next line."""
        src, sep, path = self.src, self.sep, self.path
        title_cells, title_line, found = self._header_row("", "section title")
        title_cells = _trim(title_cells)
        if len(title_cells) != 1 or title_cells[0] not in SECTION_TITLES:
            raise self.error(title_line, 1, f"expected a section title (one of {', '.join(SECTION_TITLES)}), found {found!r}")
        title = title_cells[0]

        rate_cells, rate_line, found = self._header_row(title, "rate line (Hz)")
        rate_cells = _trim(rate_cells)
        rate = _number(rate_cells[0] if rate_cells else "", sep)
        if len(rate_cells) != 1 or rate is None or not (rate > 0 and math.isfinite(rate)):
            raise self.error(rate_line, 1, f"{title}: expected the rate line, one positive number in Hz, found {found!r}")

        name_cells, name_line, _ = self._header_row(title, "name row (Subject:Name per item)")
        comp_cells, comp_line, found = self._header_row(title, "component row (Frame, Sub Frame, X, Y, Z, ...)")
        comp_cells = _trim(comp_cells)
        if len(comp_cells) < 2 or comp_cells[0] != "Frame" or comp_cells[1] != "Sub Frame":
            raise self.error(comp_line, 1, f"{title}: expected the component row starting 'Frame{sep}Sub Frame', found {found!r}")
        ncols = len(comp_cells)
        for c in range(2, ncols):
            if not comp_cells[c]:
                raise self.error(comp_line, c + 1, f"{title}: expected a component label (X, Y, Z, RX, ...), found an empty cell")
        if ncols == 2:
            raise self.error(comp_line, 3, f"{title}: the component row has no data column after 'Sub Frame'")
        unit_cells, unit_line, _ = self._header_row(title, "units row (mm, deg, ...)")
        if _number(unit_cells[0], sep) is not None:
            raise self.error(unit_line, 1, f"{title}: expected the units row (mm, deg, ...) after the component row, found data")
        for cells, line, what in ((unit_cells, unit_line, "unit"), (name_cells, name_line, "name")):
            extra = [c for c in range(ncols, len(cells)) if cells[c]]
            if extra:
                raise self.error(line, extra[0] + 1, f"{title}: a {what} {cells[extra[0]]!r} beyond the last component column ({ncols})")
        unit_cells = unit_cells[:ncols] + [""] * (ncols - len(unit_cells))
        name_cells = name_cells[:ncols] + [""] * (ncols - len(name_cells))
        if any(name_cells[:2]):
            raise self.error(name_line, 1 if name_cells[0] else 2, f"{title}: expected the name row's first two cells empty (over Frame, Sub Frame)")
        if not name_cells[2]:
            raise self.error(name_line, 3, f"{title}: expected an item name (Subject:Name) over the first data column")

        scales = np.ones(ncols - 2)
        si_units: list[str] = []
        for c in range(2, ncols):
            u = unit_cells[c]
            if u not in _UNITS:
                raise self.error(unit_line, c + 1, f"{title}: unknown unit {u!r} for component {comp_cells[c]!r}; known: {', '.join(k for k in _UNITS if k)}")
            scales[c - 2] = _UNITS[u][0]
            si_units.append(_UNITS[u][1])
        channels = _channels(name_cells, comp_cells, unit_cells, si_units, ncols, title, path, name_line)

        first = src.line + 1
        frame_f, sub_f, values = self._data(title, ncols, scales)
        if frame_f.size == 0:
            raise self.error(title_line, None, f"{title} section has no data rows (its header is lines {title_line}-{unit_line}; "
                                               f"line {first} {'is the end of the file' if src.at_end() else 'ends the section'})")
        self._check_frames(frame_f, sub_f, first, title)
        return Section(title=title, rate=float(rate), frame=frame_f.astype(np.int64), sub_frame=sub_f.astype(np.int64),
                       values=values, channels=channels, line=title_line, path=path)

    def _data(self, title: str, ncols: int, scales: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Parse the data rows up to the block's end: a blank or all-separator row, a section
        title or the end of the file."""
        src = self.src
        rows = _Rows(ncols - 2)
        parser = _ArrowRows(self, title, ncols, scales)
        while True:
            start, end, final = src.block_of_rows()
            if start == end:
                break
            buf = src.buf
            # pyarrow ends rows at LF, CRLF and a lone CR: without CR its row count is the line count.
            counted = rows.n == 0 or buf.find(b"\r", start, end) >= 0
            nlines = buf.count(b"\n", start, end) + (buf[end - 1] != 10) if counted else None
            if rows.n == 0:  # size the arrays from this block's bytes per row (a row has >= ncols bytes)
                rest = max(self.size - src.offset - (end - start), 0)
                rows.reserve(nlines + int(min(rest * nlines / (end - start) * 1.02, rest / ncols)) + 1)
            # The common case: the whole block is data rows and pyarrow reads it as it is.
            added = parser.parse(rows, memoryview(buf)[start:end], nlines, whole=True)
            if added is not None:
                src.consume(end - start, added)
                continue
            chunk = buf[start:end]
            extent, ends = self._extent(chunk)
            if extent:
                part = chunk[:extent]
                nlines = part.count(b"\n") + (part[-1] != 10)
                parser.add(rows, part, src.line + 1, nlines, final and not ends and extent == len(chunk))
                src.consume(extent, nlines)
            if ends:
                break
        return rows.finish()

    def _extent(self, chunk: bytes) -> tuple[int, bool]:
        """Bytes of ``chunk`` that are data rows, and whether a line ending the block follows them."""
        at = 0
        while True:
            if at < len(chunk) and not 48 <= chunk[at] <= 57:  # a line not starting with a digit
                end = chunk.find(b"\n", at)
                line = chunk[at:end if end >= 0 else len(chunk)]
                if self._ends_block(line):
                    return at, True
            m = _ODD_LINE.search(chunk, at)
            if m is None:
                return len(chunk), False
            at = m.start() + 1

    def scan(self, part: bytes, first_line: int, title: str, ncols: int, last_in_file: bool) -> bytes:
        """The exact, slow check of rows pyarrow refused: raise the error of the first bad cell,
        or return the rows rewritten for pyarrow (cells stripped, padding removed, decimal
        points, allowed non-finite words spelled as pyarrow reads them, nan as a gap).

        A short row that is the file's last line is a truncated row: an error, or dropped.
        """
        sep = self.sep
        lines = part.decode("utf-8", errors="replace").split("\n")
        if lines[-1] == "":
            lines.pop()
        out: list[str] = []
        for r, line in enumerate(lines):
            ln = first_line + r
            line = line[:-1] if line.endswith("\r") else line
            if "\r" in line:
                raise self.error(ln, line[:line.index("\r")].count(sep) + 1, f"{title}: a carriage return inside a line; lines must end with LF or CRLF")
            cells = line.split(sep)
            n = len(cells)
            while n > ncols and not cells[n - 1].strip(" \t"):
                n -= 1
            if n > ncols:
                c = next(c for c in range(ncols, n) if cells[c].strip(" \t"))
                raise self.error(ln, c + 1, f"{title}: a value beyond the last of the {ncols} header columns, found {cells[c].strip()[:40]!r}")
            if n < ncols:
                if last_in_file and r == len(lines) - 1:
                    if self.drop_truncated:
                        self.dropped[title] = ln
                        break
                    raise self.error(ln, n + 1, f"{title}: the file seems truncated: its last row has {n} of the {ncols} cells of "
                                                f"the header (drop_truncated_last_row=True drops it)")
                raise self.error(ln, n + 1, f"{title}: expected {ncols} cells (as many as the component row), found {n}")
            fixed: list[str] = []
            for c in range(ncols):
                cell = cells[c].strip(" \t")
                if sep == ";":
                    cell = cell.replace(",", ".")
                if not cell:
                    fixed.append("")
                elif _NUMBER.fullmatch(cell):
                    if not (self.allow_nonfinite or math.isfinite(float(cell))):
                        raise self.error(ln, c + 1, f"{title}: a number out of the range of float64, found {cells[c].strip()[:40]!r}")
                    fixed.append(cell)
                elif _NONFINITE.fullmatch(cell):
                    if not self.allow_nonfinite:
                        raise self.error(ln, c + 1, f"{title}: expected a finite number or an empty cell, found {cells[c].strip()[:40]!r} "
                                                    f"(allow_nonfinite=True reads nan as a gap, inf as a value)")
                    word = cell.lstrip("+-").lower()
                    fixed.append("" if word.startswith("nan") else ("-inf" if cell.startswith("-") else "inf"))
                else:
                    raise self.error(ln, c + 1, f"{title}: expected a number or an empty cell, found {cells[c].strip()[:40]!r}")
            out.append(sep.join(fixed))
        return "".join(row + "\n" for row in out).encode("ascii")

    def _check_frames(self, frame: np.ndarray, sub: np.ndarray, first_line: int, title: str) -> None:
        """Frame and Sub Frame must be present, whole, non-negative and strictly increasing."""
        for col, arr, what in ((1, frame, "Frame"), (2, sub, "Sub Frame")):
            bad = ~np.isfinite(arr) | (arr != np.round(arr)) | (arr < 0)
            if bad.any():
                r = int(np.flatnonzero(bad)[0])
                found = "an empty cell" if np.isnan(arr[r]) else repr(float(arr[r]))
                raise self.error(first_line + r, col, f"{title}: expected a whole {what} number, found {found}")
        if frame.size > 1:
            key = frame * (sub.max() + 1) + sub
            step = np.diff(key)
            bad = np.flatnonzero(step <= 0)
            if bad.size:
                r = int(bad[0]) + 1
                how = "repeats the row before" if step[r - 1] == 0 else f"goes back after frame {int(frame[r - 1])} sub frame {int(sub[r - 1])}"
                raise self.error(first_line + r, 1, f"{title}: expected frames in strictly increasing order; frame {int(frame[r])} "
                                                    f"sub frame {int(sub[r])} {how}")


class _ArrowRows:
    """pyarrow's CSV parser on blocks of data rows of one section (float64 columns, empty
    cells null), checked against the rules; what it refuses goes through :meth:`_Reader.scan`."""

    def __init__(self, reader: _Reader, title: str, ncols: int, scales: np.ndarray) -> None:
        self.reader, self.title, self.ncols, self.scales = reader, title, ncols, scales
        self.parse_options = pa_csv.ParseOptions(delimiter=reader.sep, quote_char=False, ignore_empty_lines=False)
        self.block = max(1 << 20, reader.src.block // 4)

    def _table(self, data: bytes, width: int) -> pa.Table | None:
        """The rows as ``width`` float64 columns, or None if pyarrow refuses them."""
        names = [str(k) for k in range(width)]
        read = pa_csv.ReadOptions(column_names=names, block_size=self.block, use_threads=True)
        convert = pa_csv.ConvertOptions(column_types=dict.fromkeys(names, pa.float64()), null_values=[""],
                                        quoted_strings_can_be_null=False)
        try:
            return pa_csv.read_csv(pa.py_buffer(data), read_options=read, parse_options=self.parse_options, convert_options=convert)
        except pa.ArrowInvalid:
            return None

    def parse(self, rows: _Rows, data: bytes | memoryview, nlines: int | None, whole: bool) -> int | None:
        """Append the rows of ``data`` to ``rows`` if pyarrow reads them (``nlines`` of them, if
        not None) and they obey the rules (``whole``: also no empty frame cell, which may be a
        row ending the block); return how many, or None if refused."""
        sep = self.reader.sep.encode()
        head = bytes(data[:1 << 16])
        width = max(head.split(b"\n", 1)[0].rstrip(b"\r").count(sep) + 1, self.ncols)
        if sep == b";":
            data = bytes(data).replace(b",", b".")
        table = self._table(data, width)
        if table is None or nlines not in (None, table.num_rows) or (whole and table.column(0).null_count):
            return None
        return table.num_rows if self._accept(rows, table, width) else None

    def add(self, rows: _Rows, part: bytes, first_line: int, nlines: int, last_in_file: bool) -> None:
        """Append the rows of ``part`` (data rows starting at ``first_line``) to ``rows``, or
        raise the error of the first cell that breaks the rules."""
        if self.parse(rows, part, nlines, whole=False) is not None:
            return
        fixed = self.reader.scan(part, first_line, self.title, self.ncols, last_in_file)
        table = self._table(fixed, self.ncols) if fixed else None
        if fixed and (table is None or not self._accept(rows, table, self.ncols, strict=False)):
            raise self.reader.error(first_line, None, f"{self.title}: the data rows could not be parsed")

    def _accept(self, rows: _Rows, table: pa.Table, width: int, strict: bool = True) -> bool:
        """Copy the table into ``rows`` if it obeys the rules: padding columns empty, and (unless
        allowed) no value read from a nan or inf word."""
        cols = table.columns
        k = table.num_rows
        if any(cols[j].null_count != k for j in range(self.ncols, width)):
            return False
        rows.reserve(rows.n + k)
        r0, r1 = rows.n, rows.n + k
        rows.frame[r0:r1] = cols[0].to_numpy()
        rows.sub[r0:r1] = cols[1].to_numpy()
        block = rows.values[r0:r1]
        for j, scale in enumerate(self.scales):
            np.multiply(cols[j + 2].to_numpy(), scale, out=block[:, j])
        if strict and not self.reader.allow_nonfinite:
            nulls = sum(cols[j].null_count for j in range(2, self.ncols))
            if np.count_nonzero(np.isfinite(block)) + nulls != block.size:  # an inf, or a nan that is no empty cell
                return False
        rows.n = r1
        return True


def _trim(cells: list[str]) -> list[str]:
    """Drop trailing empty cells (padding)."""
    n = len(cells)
    while n and not cells[n - 1]:
        n -= 1
    return cells[:n]


def _channels(
    name_cells: list[str],
    comp_cells: list[str],
    unit_cells: list[str],
    si_units: list[str],
    ncols: int,
    title: str,
    path: str,
    name_line: int,
) -> dict[str, Channel]:
    """Group the data columns into channels from the name row."""
    starts = [c for c in range(2, ncols) if name_cells[c]]
    spans = list(zip(starts, starts[1:] + [ncols]))
    channels: dict[str, Channel] = {}
    order: list[str] = []
    for s, e in spans:
        raw = name_cells[s]
        for prefix in _TRACKER_PREFIXES:
            if raw.startswith(prefix):
                raw = raw[len(prefix):].strip()
                break
        subject, _, label = raw.partition(":")
        if not label:
            subject, label = None, raw
        comps = tuple(comp_cells[s:e])
        cols = tuple(range(s - 2, e - 2))
        if raw in channels and raw != name_cells[s]:
            # Tracker's angle and position blocks of one object, side by side, form one channel.
            prev = channels[raw]
            if order[-1] != raw or set(prev.components) & set(comps):
                raise ViconFormatError(path, name_line, s + 1, f"{title}: item {raw!r} appears twice (first at column {prev.file_column})")
            channels[raw] = Channel(
                raw, prev.subject, prev.label, prev.components + comps,
                prev.units + tuple(si_units[s - 2:e - 2]), prev.source_units + tuple(unit_cells[s:e]),
                prev.columns + cols, prev.file_column,
            )
            continue
        if raw in channels:
            raise ViconFormatError(
                path, name_line, s + 1, f"{title}: item {raw!r} appears twice (first at column {channels[raw].file_column})"
            )
        if len(set(comps)) != len(comps):
            raise ViconFormatError(path, name_line + 1, s + 1, f"{title}: item {raw!r} has a repeated component in {comps}")
        channels[raw] = Channel(
            raw, subject, label, comps, tuple(si_units[s - 2:e - 2]), tuple(unit_cells[s:e]), cols, s + 1
        )
        order.append(raw)
    return channels


def _number(cell: str, sep: str) -> float | None:
    """A cell as a float, or None if it is not a number."""
    if sep == ";":
        cell = cell.replace(",", ".")
    try:
        return float(cell)
    except ValueError:
        return None


def missing_frames(section: Section) -> np.ndarray:
    """Frame numbers absent from a section whose rows should be consecutive frames
    (:attr:`Section.missing_frames`)."""
    return section.missing_frames
