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

import math
import os
import warnings
from dataclasses import dataclass, field
from typing import NoReturn, Sequence

import numpy as np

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

    def gaps(self) -> dict[str, GapReport]:
        """Gap report of every channel, by full name."""
        out: dict[str, GapReport] = {}
        for name, ch in self.channels.items():
            missing = np.isnan(self.values[:, list(ch.columns)]).any(axis=1)
            out[name] = GapReport(name, int(missing.sum()), self.n_rows, _runs(self.frame, missing))
        return out


@dataclass
class ViconFile:
    """A whole export: its sections by title, and the separator found."""

    path: str
    separator: str
    sections: dict[str, Section]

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


def read_vicon_csv(path: str | os.PathLike[str], separator: str | None = None) -> ViconFile:
    """Read a Vicon Nexus or Tracker CSV export.

    ``separator`` is ``","`` or ``";"``; by default it is detected from the first line.
    Raises :class:`ViconFormatError` for a malformed file and ``OSError`` if it cannot be read.
    """
    p = os.fspath(path)
    with open(p, "rb") as fh:
        raw = fh.read()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        # Older exports on Windows are in a single-byte code page; keep going, but only if
        # the bad byte is in a name (numbers are ASCII either way).
        text = raw.decode("cp1252", errors="replace").lstrip("\ufeff")
        if "\ufffd" in text:
            raise ViconFormatError(p, None, None, f"not UTF-8 or cp1252 text ({exc})") from None
    return read_vicon_text(text, path=p, separator=separator)


def _detect_separator(lines: list[str]) -> str | None:
    """The separator: the character after ``Frame`` on the first component row."""
    for line in lines:
        t = line.strip()
        if t.startswith("Frame") and len(t) > 5 and t[5] in ",;":
            return t[5]
    return None


def _is_empty(line: str, sep: str) -> bool:
    return not line.strip().replace(sep, "").strip()


def _cells(line: str, sep: str) -> list[str]:
    return [c.strip() for c in line.split(sep)]


def _trim(cells: list[str]) -> list[str]:
    """Drop trailing empty cells (padding)."""
    n = len(cells)
    while n and not cells[n - 1]:
        n -= 1
    return cells[:n]


def read_vicon_text(text: str, path: str = "<text>", separator: str | None = None) -> ViconFile:
    """Parse the text of a Vicon CSV export; see :func:`read_vicon_csv`."""
    text = text.lstrip("\ufeff")
    lines = text.splitlines()
    n = len(lines)
    i = 0
    while i < n and not lines[i].strip():
        i += 1
    if i == n:
        raise ViconFormatError(path, None, None, "the file is empty; expected a section title such as 'Trajectories'")
    sep = separator or _detect_separator(lines)
    if sep is None:
        raise ViconFormatError(
            path, None, None, "no component row ('Frame,Sub Frame,...') found; this is not a Vicon CSV export"
        )
    if sep not in (",", ";"):
        raise ViconFormatError(path, None, None, f"separator must be ',' or ';', not {sep!r}")
    sections: dict[str, Section] = {}
    while True:
        while i < n and _is_empty(lines[i], sep):
            i += 1
        if i == n:
            break
        sec, i = _read_section(lines, i, sep, path)
        if sec.title in sections:
            raise ViconFormatError(
                path, sec.line, 1, f"a second {sec.title!r} section; the first is at line {sections[sec.title].line}"
            )
        sections[sec.title] = sec
    return ViconFile(path=path, separator=sep, sections=sections)


def _read_section(lines: list[str], i: int, sep: str, path: str) -> tuple[Section, int]:
    """Read the section starting at line index ``i``; return it and the index after it."""
    n = len(lines)
    title_cells = _trim(_cells(lines[i], sep))
    title_line = i + 1
    if len(title_cells) != 1 or title_cells[0] not in SECTION_TITLES:
        found = lines[i].strip()[:60]
        raise ViconFormatError(
            path, title_line, 1, f"expected a section title (one of {', '.join(SECTION_TITLES)}), found {found!r}"
        )
    title = title_cells[0]

    def need(k: int, what: str) -> str:
        if k >= n or _is_empty(lines[k], sep):
            raise ViconFormatError(path, k + 1, 1, f"{title}: expected the {what}, found an empty line or the end of file")
        return lines[k]

    rate_cells = _trim(_cells(need(i + 1, "rate line (Hz)"), sep))
    rate = _number(rate_cells[0] if rate_cells else "", sep)
    if len(rate_cells) != 1 or rate is None or not (rate > 0 and math.isfinite(rate)):
        raise ViconFormatError(path, i + 2, 1, f"{title}: expected the rate line, one positive number in Hz, found {lines[i + 1].strip()[:60]!r}")

    name_cells = _cells(need(i + 2, "name row (Subject:Name per item)"), sep)
    comp_cells = _trim(_cells(need(i + 3, "component row (Frame, Sub Frame, X, Y, Z, ...)"), sep))
    if len(comp_cells) < 2 or comp_cells[0] != "Frame" or comp_cells[1] != "Sub Frame":
        raise ViconFormatError(
            path, i + 4, 1, f"{title}: expected the component row starting 'Frame{sep}Sub Frame', found {lines[i + 3].strip()[:60]!r}"
        )
    ncols = len(comp_cells)
    for c in range(2, ncols):
        if not comp_cells[c]:
            raise ViconFormatError(path, i + 4, c + 1, f"{title}: expected a component label (X, Y, Z, RX, ...), found an empty cell")
    if ncols == 2:
        raise ViconFormatError(path, i + 4, 3, f"{title}: the component row has no data column after 'Sub Frame'")
    unit_cells = _cells(need(i + 4, "units row (mm, deg, ...)"), sep)
    if _number(unit_cells[0], sep) is not None:
        raise ViconFormatError(path, i + 5, 1, f"{title}: expected the units row (mm, deg, ...) after the component row, found data")
    unit_cells = unit_cells + [""] * (ncols - len(unit_cells))
    extra_units = _trim(unit_cells[ncols:])
    if extra_units:
        raise ViconFormatError(path, i + 5, ncols + 1, f"{title}: a unit {extra_units[-1]!r} beyond the last component column")
    extra_names = _trim(name_cells[ncols:])
    if extra_names:
        raise ViconFormatError(path, i + 3, ncols + 1, f"{title}: a name {extra_names[-1]!r} beyond the last component column")
    name_cells = name_cells + [""] * (ncols - len(name_cells))
    if any(name_cells[:2]):
        raise ViconFormatError(path, i + 3, 1 if name_cells[0] else 2, f"{title}: expected the name row's first two cells empty (over Frame, Sub Frame)")
    if not name_cells[2]:
        raise ViconFormatError(path, i + 3, 3, f"{title}: expected an item name (Subject:Name) over the first data column")

    scales = np.ones(ncols - 2)
    si_units: list[str] = []
    for c in range(2, ncols):
        u = unit_cells[c]
        if u not in _UNITS:
            raise ViconFormatError(
                path, i + 5, c + 1, f"{title}: unknown unit {u!r} for component {comp_cells[c]!r}; known: {', '.join(k for k in _UNITS if k)}"
            )
        scales[c - 2] = _UNITS[u][0]
        si_units.append(_UNITS[u][1])

    channels = _channels(name_cells, comp_cells, unit_cells, si_units, ncols, title, path, i + 3)

    # The data block: up to a blank or all-separator row, or a new section's title.
    start = i + 5
    k = start
    while k < n:
        line = lines[k]
        if not line[:1].isdigit():  # a data row starts with its frame number: the fast path
            if _is_empty(line, sep):
                break
            head = _trim(_cells(line, sep))
            if head and head[0] in SECTION_TITLES:
                break
        k += 1
    block = lines[start:k]
    data = _parse_block(block, sep, ncols, path, start + 1, title)
    frame_f, sub_f = data[:, 0], data[:, 1]
    _check_frames(frame_f, sub_f, block, sep, path, start + 1, title)
    values = data[:, 2:]
    values *= scales
    sec = Section(
        title=title,
        rate=float(rate),
        frame=frame_f.astype(np.int64),
        sub_frame=sub_f.astype(np.int64),
        values=values,
        channels=channels,
        line=title_line,
        path=path,
    )
    return sec, k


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


def _parse_block(block: list[str], sep: str, ncols: int, path: str, first_line: int, title: str) -> np.ndarray:
    """Parse the data rows into an (n, ncols) float array, NaN for empty cells.

    The rows are normalised in Python (trailing padding, short rows), then numpy's C parser
    reads the whole block at once.
    """
    if not block:
        return np.empty((0, ncols))
    want = ncols - 1
    strip_chars = sep + " \t"
    rows = block
    if any(line.count(sep) != want for line in block):
        rows = []
        for r, line in enumerate(block):
            k = line.count(sep)
            if k != want:
                line = line.rstrip(strip_chars)
                k = line.count(sep)
                if k > want:
                    raise ViconFormatError(
                        path, first_line + r, ncols + 1, f"{title}: a value beyond the last of the {ncols} header columns"
                    )
                line = line + sep * (want - k)
            rows.append(line)
    # One flat, comma-separated string: rows joined by the separator, so that row ends need
    # no special case; empty cells become "nan" (two passes cover runs of empty cells).
    text = sep.join(rows)
    if sep == ";":
        text = text.replace(",", ".").replace(";", ",")
    text = text.replace(",,", ",nan,").replace(",,", ",nan,")
    if text.startswith(","):
        text = "nan" + text
    if text.endswith(","):
        text = text + "nan"
    # On a cell it cannot read, fromstring raises (numpy >= 2.3) or stops with a warning
    # (older numpy); either way the slow scan then finds and names the cell.
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            flat = np.fromstring(text, dtype=np.float64, sep=",")
    except ValueError:
        flat = np.empty(0)
    if flat.size != len(block) * ncols:
        _diagnose(block, sep, path, first_line, title)
    return flat.reshape(len(block), ncols)


def _diagnose(block: list[str], sep: str, path: str, first_line: int, title: str) -> NoReturn:
    """Find the first cell that is not a number and raise an error naming it."""
    for r, line in enumerate(block):
        for c, cell in enumerate(line.split(sep)):
            cell = cell.strip()
            if cell and _number(cell, sep) is None:
                raise ViconFormatError(path, first_line + r, c + 1, f"{title}: expected a number or an empty cell, found {cell[:40]!r}")
    raise ViconFormatError(path, first_line, None, f"{title}: the data block could not be parsed")


def _check_frames(
    frame: np.ndarray, sub: np.ndarray, block: list[str], sep: str, path: str, first_line: int, title: str
) -> None:
    """Frame and Sub Frame must be present, whole, non-negative and increasing."""
    for col, arr, what in ((1, frame, "Frame"), (2, sub, "Sub Frame")):
        bad = ~np.isfinite(arr) | (arr != np.round(arr)) | (arr < 0)
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            raise ViconFormatError(path, first_line + r, col, f"{title}: expected a whole {what} number, found {block[r].split(sep)[col - 1].strip()!r}")
    if frame.size > 1:
        key = frame * (sub.max() + 1) + sub
        bad = np.flatnonzero(np.diff(key) <= 0)
        if bad.size:
            r = int(bad[0]) + 1
            raise ViconFormatError(
                path, first_line + r, 1, f"{title}: expected frames in increasing order, frame {int(frame[r])} sub frame {int(sub[r])} follows frame {int(frame[r - 1])} sub frame {int(sub[r - 1])}"
            )


def missing_frames(section: Section) -> np.ndarray:
    """Frame numbers absent from a section whose rows should be consecutive frames."""
    if section.n_rows == 0:
        return np.empty(0, dtype=np.int64)
    full = np.arange(section.frame[0], section.frame[-1] + 1)
    return np.setdiff1d(full, section.frame)
