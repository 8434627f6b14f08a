"""Fast tables of floats: CSV and Parquet through pyarrow, whole or in chunks.

Every table of the trial format (sensor files, distances, reference,
estimates) is a header of column names and rows of numbers. This module reads
and writes them with pyarrow's multithreaded CSV reader and writer, or as
Parquet (chosen by the file's suffix, :func:`table_format`), behind the
checks of the trial format: a missing file, an empty header, ragged rows and
cells that are not numbers are refused with the file, the row (1 = the header
line) and the column named; so are binary data (a Parquet file named ``.csv``)
and CR-only line endings, from the first block of the file. Header names may be
double-quoted. Empty cells (and ``nan``, ``NaN``) are NaN; NaN is
written as an empty CSV cell. Floats are written with the shortest decimal
that reads back to the same double, so a CSV round trip is exact, as a Parquet
one is.

:func:`iter_table` reads a table in chunks of rows (pyarrow's streaming CSV
reader, Parquet batches) and :class:`TableWriter` writes one chunk after the
other, so a long trial can pass through in bounded memory. Every file is
written through :func:`ckf_pin.safeio.atomic_file` (a temporary file renamed
when complete).

pyarrow is imported on first use.
"""

from __future__ import annotations

import contextlib
import io
import re
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Literal

import numpy as np

from .errors import InputError

if TYPE_CHECKING:
    import pyarrow as pa

TableFormat = Literal["csv", "parquet"]
PARQUET_SUFFIXES = (".parquet", ".pq")
DEFAULT_CHUNK_ROWS = 65536
"""Rows per chunk of :func:`iter_table` and per Parquet row group written."""
NULL_VALUES = ["", "nan", "NaN", "NAN", "-nan", "-NaN", "NA", "N/A", "null", "NULL"]
"""CSV cells read as NaN."""
_BLANK_LINE = re.compile(rb"\n(?=[ \t\r]*\n)")
_BLOCK_BYTES = 1 << 24
"""Bytes per block of the streaming CSV reader (16 MiB)."""


def table_format(path: str | Path) -> TableFormat:
    """"parquet" for a ``.parquet`` / ``.pq`` file, else "csv"."""
    return "parquet" if Path(path).suffix.lower() in PARQUET_SUFFIXES else "csv"


# --------------------------------------------------------------------------- reading
def _check_file(path: Path) -> None:
    if not path.is_file():
        raise InputError(str(path), "file", "not found")


_SNIFF_BYTES = 1 << 16
"""Bytes at the start of a CSV checked for binary data and CR-only line endings."""


def check_csv_text(path: str | Path, head: bytes) -> None:
    """Refuse a "CSV" whose first bytes are binary data or end their lines with CR alone.

    Parameters
    ----------
    path : path
        The file, for the message.
    head : bytes
        Its first bytes (a block of up to 64 KiB is enough).

    Raises
    ------
    InputError
        Parquet bytes (``PAR1``) or NUL bytes, or CR-only line endings (classic Mac OS).
    """
    if head.startswith(b"PAR1"):
        raise InputError(str(path), "file", "binary data, not CSV text: a Parquet file (it starts with PAR1); "
                         "name it .parquet")
    if b"\0" in head:
        raise InputError(str(path), "file", "binary data (NUL bytes), not CSV text; expected UTF-8 text with "
                         "comma-separated columns (a Parquet file? name it .parquet)")
    if b"\r" in head and b"\n" not in head:
        raise InputError(str(path), "line endings", "lines end with CR alone (classic Mac OS); expected LF or "
                         "CRLF line endings (convert the file, e.g. tr '\\r' '\\n' < in.csv > out.csv)")


def _header_name(cell: str) -> str:
    """A header cell without its surrounding space and double quotes (a doubled quote inside is one quote)."""
    name = cell.strip()
    if len(name) >= 2 and name[0] == name[-1] == '"':
        name = name[1:-1].replace('""', '"').strip()
    return name


def _csv_header(path: Path) -> tuple[list[str], int]:
    """Column names of a CSV's first line (double quotes around a name are dropped), and the byte length of that line.

    Raises
    ------
    InputError
        An empty file, binary data or CR-only line endings (:func:`check_csv_text`).
    """
    with path.open("rb") as fh:
        check_csv_text(path, fh.read(_SNIFF_BYTES))
        fh.seek(0)
        line = fh.readline()
    text = line.decode("utf-8-sig", errors="replace")
    header = [_header_name(h) for h in text.strip().split(",")]
    if not header or header == [""]:
        raise InputError(str(path), "header", "empty file; expected a header line of column names")
    return header, len(line)


def _diagnose_csv(path: Path, header: list[str], first_line: int = 2) -> InputError:
    """The first bad row of a CSV that pyarrow refused (slow: the error path only)."""
    with path.open(encoding="utf-8-sig", errors="replace") as fh:
        for number, line in enumerate(fh, start=1):
            if number < first_line:
                continue
            text = line.rstrip("\r\n")
            if not text.strip():
                continue
            cells = text.split(",")
            if len(cells) != len(header):
                return InputError(str(path), f"row {number}", f"{len(cells)} values, but the header has "
                                  f"{len(header)} column names; not a rectangular numeric table")
            for name, cell in zip(header, cells, strict=True):
                value = cell.strip()
                if value in NULL_VALUES:
                    continue
                try:
                    float(value)
                except ValueError:
                    return InputError(str(path), f"{name} (row {number})", f"{value!r} is not a number")
    return InputError(str(path), "rows", "not a rectangular numeric table")


def _csv_options(header: list[str], columns: Sequence[str] | None, skip_rows: int = 1,
                 use_threads: bool = True, block_size: int | None = None) -> tuple[Any, Any, Any]:
    import pyarrow as pa
    import pyarrow.csv as pcsv

    # arrow needs distinct names; duplicates get a private suffix and are never selected
    names = [n if n not in header[:i] else f"{n}\0{i}" for i, n in enumerate(header)]
    read = pcsv.ReadOptions(column_names=names, skip_rows=skip_rows, use_threads=use_threads,
                            **({} if block_size is None else {"block_size": block_size}))
    # no quoting: the trial format's cells are plain numbers (a quoted "3" is refused, not read as 3)
    parse = pcsv.ParseOptions(delimiter=",", quote_char=False)
    wanted = list(columns) if columns is not None else names
    convert = pcsv.ConvertOptions(column_types={n: pa.float64() for n in names}, null_values=NULL_VALUES,
                                  strings_can_be_null=True, include_columns=wanted)
    return read, parse, convert


def _to_matrix(table: pa.Table | pa.RecordBatch, names: Sequence[str]) -> np.ndarray:
    """(rows, columns) float array; nulls are NaN."""
    import pyarrow as pa

    n = table.num_rows
    out = np.empty((n, len(names)))
    for j, name in enumerate(names):
        column = table.column(name)
        # chunk by chunk from the value buffer, nulls filled first: to_numpy imports pandas (0.2 s)
        chunks = column.chunks if hasattr(column, "chunks") else [column]
        row = 0
        for chunk in chunks:
            if chunk.type != pa.float64():
                chunk = chunk.cast(pa.float64(), safe=False)  # integers beyond 2**53 round, as numpy's would
            if chunk.null_count:
                chunk = chunk.fill_null(np.nan)
            values = chunk.buffers()[1]
            out[row:row + len(chunk), j] = np.frombuffer(values, dtype=np.float64, count=len(chunk),
                                                         offset=8 * chunk.offset) if len(chunk) else []
            row += len(chunk)
    return out


def read_header(path: str | Path) -> list[str]:
    """The column names of a CSV or Parquet table.

    Raises
    ------
    InputError
        A missing file, an empty CSV, or an unreadable Parquet file.
    """
    path = Path(path)
    _check_file(path)
    if table_format(path) == "parquet":
        return list(_parquet_file(path).schema_arrow.names)
    return _csv_header(path)[0]


def _parquet_file(path: Path) -> Any:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        # no pre-buffering: it would hold every row group's column chunks of the file (memory of its size)
        return pq.ParquetFile(path, pre_buffer=False)
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(str(path), "file", f"not a readable Parquet file: {exc}") from None


def _parquet_columns(path: Path, pf: Any, columns: Sequence[str] | None) -> list[str]:
    import pyarrow as pa

    schema = pf.schema_arrow  # a property that converts the Parquet schema on every access
    names = list(schema.names)
    wanted = names if columns is None else list(columns)
    for name in wanted:
        if name not in names:
            continue
        kind = schema.field(name).type
        if not (pa.types.is_floating(kind) or pa.types.is_integer(kind) or pa.types.is_boolean(kind)
                or pa.types.is_null(kind)):
            raise InputError(str(path), name, f"column of type {kind}; expected numbers")
    return [n for n in wanted if n in names]


def read_table(path: str | Path, columns: Sequence[str] | None = None,
               max_rows: int | None = None) -> tuple[list[str], np.ndarray]:
    """Header and float data (rows, columns) of a CSV or Parquet table; empty cells are NaN.

    Parameters
    ----------
    path : path
        ``.csv`` (any other suffix) or ``.parquet`` / ``.pq``.
    columns : sequence of str, optional
        Read only these columns (those present, in this order); the returned
        header is then the selected names. None: every column.
    max_rows : int, optional
        Read only the first rows (e.g. the two frames the reference
        initialisation needs); None: all.

    Raises
    ------
    InputError
        A missing file, an empty header, no data rows, ragged rows or a cell
        that is not a number (the row and column are named).
    """
    path = Path(path)
    _check_file(path)
    if table_format(path) == "parquet":
        return _read_parquet(path, columns, max_rows)
    header, header_bytes = _csv_header(path)
    import pyarrow as pa
    import pyarrow.csv as pcsv

    selected = None if columns is None else [c for c in columns if c in header]
    read, parse, convert = _csv_options(header, selected)
    try:
        if max_rows is None:
            table = pcsv.read_csv(path, read_options=read, parse_options=parse, convert_options=convert)
        else:
            table = _read_csv_head(path, header_bytes, max_rows, read, parse, convert)
    except pa.ArrowInvalid:
        raise _diagnose_csv(path, header) from None
    names = list(table.column_names)
    if table.num_rows == 0:
        raise InputError(str(path), "rows", "no data rows")
    data = _to_matrix(table, names)
    return ([n for n in header if n in names] if selected is None else names), data


def _read_csv_head(path: Path, header_bytes: int, max_rows: int, read: Any, parse: Any, convert: Any) -> pa.Table:
    """The first ``max_rows`` data rows of a CSV, reading only as far as they go."""
    import pyarrow.csv as pcsv

    lines: list[bytes] = []
    with path.open("rb") as fh:
        fh.seek(header_bytes)
        while len(lines) < max_rows:
            line = fh.readline()
            if not line:
                break
            if line.strip():
                lines.append(line if line.endswith(b"\n") else line + b"\n")
    read.skip_rows = 0
    return pcsv.read_csv(io.BytesIO(b"".join(lines)), read_options=read, parse_options=parse,
                         convert_options=convert)


def _read_parquet(path: Path, columns: Sequence[str] | None, max_rows: int | None) -> tuple[list[str], np.ndarray]:
    import pyarrow as pa

    pf = _parquet_file(path)
    names = _parquet_columns(path, pf, columns)
    try:
        if max_rows is None:
            table = pf.read(columns=names)
        else:
            batch = next(pf.iter_batches(batch_size=max(1, max_rows), columns=names), None)
            arrow_schema = pf.schema_arrow
            schema = pa.schema([arrow_schema.field(n) for n in names])
            table = pa.Table.from_batches([] if batch is None else [batch], schema=schema)
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(str(path), "file", f"not a readable Parquet file: {exc}") from None
    if table.num_rows == 0:
        raise InputError(str(path), "rows", "no data rows")
    return names, _to_matrix(table, names)


def count_rows(path: str | Path) -> int:
    """Data rows of a table without parsing it (Parquet: its metadata; CSV: its non-empty lines after the header)."""
    path = Path(path)
    _check_file(path)
    if table_format(path) == "parquet":
        return int(_parquet_file(path).metadata.num_rows)
    count = blank = 0
    tail = b"\n"  # the bytes before the block (the start of the file begins a line)
    with path.open("rb") as fh:
        while True:
            block = fh.read(_BLOCK_BYTES)
            if not block:
                break
            count += block.count(b"\n")
            joined = tail[-1:] + block
            blank += len(_BLANK_LINE.findall(joined))
            tail = block
    if tail[-1:] != b"\n":
        count += 1  # a last line without its newline
    return max(0, count - 1 - blank)


def iter_table(path: str | Path, columns: Sequence[str] | None = None,
               chunk_rows: int = DEFAULT_CHUNK_ROWS) -> Iterator[tuple[list[str], np.ndarray, int]]:
    """Read a table in chunks: ``(header, data, first_row)`` per chunk, in order.

    ``data`` has at most about ``chunk_rows`` rows (CSV: whole blocks of the
    streaming reader, split to ``chunk_rows``); ``first_row`` is the index
    (0-based, data rows) of its first row. Memory stays bounded by the chunk.

    Raises
    ------
    InputError
        As :func:`read_table`, for the chunk where the problem is.
    """
    path = Path(path)
    _check_file(path)
    if chunk_rows < 1:
        raise ValueError("chunk_rows must be >= 1")
    if table_format(path) == "parquet":
        yield from _iter_parquet(path, columns, chunk_rows)
        return
    header, _ = _csv_header(path)
    import pyarrow as pa
    import pyarrow.csv as pcsv

    selected = None if columns is None else [c for c in columns if c in header]
    # about chunk_rows rows per block: 24 bytes per cell is a generous estimate
    block = int(min(max(1 << 16, chunk_rows * len(header) * 24), 1 << 28))
    read, parse, convert = _csv_options(header, selected, block_size=block)
    first = 0
    try:
        reader = pcsv.open_csv(path, read_options=read, parse_options=parse, convert_options=convert)
        names = list(reader.schema.names)
        out_header = [n for n in header if n in names] if selected is None else names
        for batch in reader:
            data = _to_matrix(batch, names)
            for lo in range(0, len(data), chunk_rows):
                part = data[lo:lo + chunk_rows]
                yield out_header, part, first
                first += len(part)
    except pa.ArrowInvalid:
        raise _diagnose_csv(path, header) from None
    if first == 0:
        raise InputError(str(path), "rows", "no data rows")


def _iter_parquet(path: Path, columns: Sequence[str] | None,
                  chunk_rows: int) -> Iterator[tuple[list[str], np.ndarray, int]]:
    import pyarrow as pa

    pf = _parquet_file(path)
    names = _parquet_columns(path, pf, columns)
    first = 0
    try:
        for batch in pf.iter_batches(batch_size=chunk_rows, columns=names):
            data = _to_matrix(batch, names)
            yield names, data, first
            first += len(data)
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(str(path), "file", f"not a readable Parquet file: {exc}") from None
    if first == 0:
        raise InputError(str(path), "rows", "no data rows")


# --------------------------------------------------------------------------- writing
def _arrow_table(columns: Mapping[str, np.ndarray], nan_as_null: bool) -> pa.Table:
    import pyarrow as pa

    arrays, n = [], None
    for name, values in columns.items():
        v = np.ascontiguousarray(values, dtype=float).reshape(-1)
        if n is None:
            n = len(v)
        elif len(v) != n:
            raise ValueError(f"column {name!r} has {len(v)} values, others {n}")
        # built from buffers: pa.array(ndarray) imports pandas (0.2 s of a run)
        mask = np.isnan(v) if nan_as_null else None
        validity = (pa.py_buffer(np.packbits(~mask, bitorder="little"))
                    if mask is not None and mask.any() else None)
        arrays.append(pa.Array.from_buffers(pa.float64(), len(v), [validity, pa.py_buffer(v)],
                                            null_count=-1 if validity is not None else 0))
    return pa.Table.from_arrays(arrays, names=list(columns))


CSV_PIECE_ROWS = 8192
"""Rows formatted per piece of a CSV write; pieces are formatted on two threads (pyarrow releases the GIL)."""


def _write_csv_rows(table: Any, fh: IO[bytes]) -> None:
    """Append a table's rows (no header) to a CSV file, formatting pieces on two threads, in order.

    Formatting numbers is most of the time of a CSV write; the pieces' bytes
    are exactly what one ``pyarrow.csv.write_csv`` of the whole table writes.
    """
    import pyarrow as pa
    import pyarrow.csv as pcsv

    options = pcsv.WriteOptions(include_header=False, batch_size=CSV_PIECE_ROWS)
    n = table.num_rows
    if n <= 2 * CSV_PIECE_ROWS:
        pcsv.write_csv(table, fh, options)
        return
    from concurrent.futures import ThreadPoolExecutor

    def piece(lo: int) -> Any:
        sink = pa.BufferOutputStream()
        pcsv.write_csv(table.slice(lo, CSV_PIECE_ROWS), sink, options)
        return sink.getvalue()

    with ThreadPoolExecutor(max_workers=2) as pool:
        for buf in pool.map(piece, range(0, n, CSV_PIECE_ROWS)):
            fh.write(memoryview(buf))


class TableWriter:
    """Write a table chunk by chunk (CSV or Parquet by suffix), atomically.

    Use as a context manager; each :meth:`write` appends rows. The file
    appears under its name only when the context exits without error.

    Parameters
    ----------
    path : path
    names : sequence of str
        Column names, in order; every :meth:`write` gives these columns.
    row_group_rows : int
        Parquet: rows per row group (memory of a chunked reader).
    """

    def __init__(self, path: str | Path, names: Sequence[str], row_group_rows: int = DEFAULT_CHUNK_ROWS) -> None:
        self.path = Path(path)
        self.names = list(names)
        self.format = table_format(self.path)
        self.row_group_rows = row_group_rows
        self.rows = 0
        self._stack: contextlib.ExitStack | None = None
        self._fh: IO[bytes] | None = None
        self._pq: Any = None

    def __enter__(self) -> TableWriter:
        from .safeio import atomic_file

        stack = contextlib.ExitStack()
        try:
            tmp = stack.enter_context(atomic_file(self.path))
            if self.format == "parquet":
                import pyarrow as pa
                import pyarrow.parquet as pq

                schema = pa.schema([(n, pa.float64()) for n in self.names])
                # no dictionary pages: float columns do not repeat (3x faster writes, smaller files)
                self._pq = pq.ParquetWriter(str(tmp), schema, compression="zstd", use_dictionary=False)
                stack.callback(self._pq.close)
            else:
                self._fh = stack.enter_context(tmp.open("wb"))
                self._fh.write((",".join(self.names) + "\n").encode())
        except BaseException:
            stack.close()
            raise
        self._stack = stack
        return self

    def write(self, columns: Mapping[str, np.ndarray]) -> None:
        """Append rows: ``{name: (n,) values}`` for every column (NaN: an empty CSV cell)."""
        if list(columns) != self.names:
            raise ValueError(f"expected the columns {self.names}, got {list(columns)}")
        table = _arrow_table(columns, nan_as_null=self.format == "csv")
        if table.num_rows == 0:
            return
        if self._pq is not None:
            self._pq.write_table(table, row_group_size=self.row_group_rows)
        else:
            assert self._fh is not None
            _write_csv_rows(table, self._fh)
        self.rows += table.num_rows

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        assert self._stack is not None
        stack, self._stack = self._stack, None
        if exc_type is None:
            stack.close()  # closes the file, then renames it into place
        else:
            stack.__exit__(exc_type, exc, tb)  # type: ignore[arg-type]


def write_table(path: str | Path, columns: Mapping[str, np.ndarray]) -> None:
    """Write named 1-D float columns as CSV or Parquet (by suffix), atomically; NaN is an empty CSV cell."""
    n = len(np.asarray(next(iter(columns.values())))) if columns else 0
    with TableWriter(path, list(columns)) as writer:  # in slices: the columns are copied one slice at a time
        for lo in range(0, n, DEFAULT_CHUNK_ROWS):
            writer.write({k: np.asarray(v)[lo:lo + DEFAULT_CHUNK_ROWS] for k, v in columns.items()})
