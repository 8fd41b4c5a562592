"""A sweep's table of runs on disk, written chunk by chunk and resumable.

Two formats hold the same rows (one per run: ``run``, the sampled parameter
columns, then the metrics of :func:`ppc_mav.sim.batch.fly_metrics`):

* CSV (``runs.csv``, the default): rows are appended as chunks finish. A
  sweep killed mid-write leaves at most one torn last line; :meth:`CsvStore.done`
  cuts it off and reports which runs are whole. Cells: numbers as Python's
  shortest round-trip ``repr`` (so a value read back is the same float),
  ``true``/``false``, and an empty cell for a missing value (None).
* Parquet (``runs.parquet``, needs pyarrow): each chunk is one part file,
  written to a temporary name and renamed, so a part is whole or absent;
  when every run is done the parts are joined into ``runs.parquet``, one
  row group per part.

Either way the finished table is sorted by ``run`` and nothing holds more
than one chunk of rows in memory: reading back (:meth:`rows`) streams.
"""

from __future__ import annotations

import csv
import heapq
import io
import os
from pathlib import Path

import numpy as np

#: Metric columns that are not floats; every other metric is a float (or None).
METRIC_TYPES = {"funnel_held": "bool", "diverged": "bool", "engine": "str"}


class StoreError(Exception):
    """The output folder holds a table that cannot be continued (says why)."""


def column_type(name: str, param_types: dict) -> str:
    if name == "run":
        return "int"
    return param_types.get(name) or METRIC_TYPES.get(name, "float")


def cast(value, kind: str):
    """``value`` as the column type ``kind`` (None stays None)."""
    if value is None:
        return None
    if kind == "float":
        return float(value)
    if kind == "int":
        return int(value)
    if kind == "bool":
        return bool(value)
    return str(value)


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _parse(text: str, kind: str):
    if text == "":
        return None
    if kind == "float":
        return float(text)
    if kind == "int":
        return int(text)
    if kind == "bool":
        if text not in ("true", "false"):
            raise ValueError(f"not a boolean: {text!r}")
        return text == "true"
    return text


class CsvStore:
    """``runs.csv`` in the output folder (see module doc)."""

    name = "runs.csv"

    def __init__(self, folder: Path, param_types: dict):
        self.path = Path(folder) / self.name
        self.param_types = dict(param_types)
        self.columns: list[str] | None = None
        self._blocks: list[tuple[int, int]] = []  # byte ranges of the file that are sorted by run
        self._total = 0

    def _types(self):
        return [column_type(c, self.param_types) for c in self.columns]

    def done(self, total: int) -> np.ndarray:
        """Which runs are whole in the file (bool array of ``total``); cuts a torn last line off."""
        self._total = total
        done = np.zeros(total, dtype=bool)
        self._blocks = []
        if not self.path.exists():
            return done
        keep = 0
        with self.path.open("rb") as fh:
            header = fh.readline()
            if not header.endswith(b"\n"):
                header = b""
            else:
                self.columns = next(csv.reader([header.decode("utf-8")]))
                keep = fh.tell()
                width, last, start = len(self.columns), -1, keep
                for number, line in enumerate(fh, start=2):
                    if not line.endswith(b"\n"):
                        break  # torn by a kill mid-write: dropped and flown again
                    fields = next(csv.reader([line.decode("utf-8")]))
                    try:
                        if len(fields) != width:
                            raise ValueError(f"{len(fields)} fields, the header has {width}")
                        run = int(fields[0])
                        if not 0 <= run < total:
                            raise ValueError(f"run {run} is outside 0..{total - 1}")
                        if done[run]:
                            raise ValueError(f"run {run} appears twice")
                    except ValueError as exc:
                        raise StoreError(
                            f"{self.path}: line {number}: {exc}; move the file away to start over"
                        ) from None
                    done[run] = True
                    if run < last:
                        self._blocks.append((start, keep))
                        start = keep
                    last = run
                    keep += len(line)
                if keep > start:
                    self._blocks.append((start, keep))
        if keep < self.path.stat().st_size:
            with self.path.open("r+b") as fh:
                fh.truncate(keep)
        if not header:
            self.columns = None
        return done

    def append(self, rows: list[dict]) -> None:
        """Write one chunk's rows (already sorted by run) and flush them to the OS."""
        if not rows:
            return
        new = self.columns is None
        if new:
            self.columns = list(rows[0])
            if len(set(self.columns)) != len(self.columns):
                raise StoreError(f"{self.path}: a parameter column has the name of a metric: {self.columns}")
        elif list(rows[0]) != self.columns:
            raise StoreError(
                f"{self.path}: its columns are not those of the rows flown now "
                f"(was the project updated mid-sweep?); use another --out"
            )
        types = self._types()
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        if new:
            writer.writerow(self.columns)
        for row in rows:
            writer.writerow([_cell(cast(row[c], t)) for c, t in zip(self.columns, types)])
        with self.path.open("a", newline="", encoding="utf-8") as fh:
            fh.write(buf.getvalue())

    def finish(self) -> None:
        """Sort the file by run if a resume appended runs out of order (a k-way merge of sorted blocks)."""
        self.done(self._total)
        if len(self._blocks) <= 1:
            return
        tmp = self.path.with_suffix(".csv.tmp")
        with self.path.open("rb") as fh:
            header = fh.readline()
        sources = [self._lines(a, b) for a, b in self._blocks]
        with tmp.open("wb") as out:
            out.write(header)
            for _, line in heapq.merge(*sources):
                out.write(line)
        os.replace(tmp, self.path)
        self._blocks = []

    def _lines(self, start: int, end: int):
        with self.path.open("rb") as fh:
            fh.seek(start)
            while fh.tell() < end:
                line = fh.readline()
                yield int(line.split(b",", 1)[0]), line

    def rows(self, columns=None):
        """The rows as dicts of typed values (only ``columns`` if given), streamed."""
        if not self.path.exists():
            return
        with self.path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader)
            types = [column_type(c, self.param_types) for c in header]
            pick = [i for i, c in enumerate(header) if columns is None or c in columns]
            for fields in reader:
                yield {header[i]: _parse(fields[i], types[i]) for i in pick}


class ParquetStore:
    """``runs.parquet`` in the output folder, built from per-chunk parts (see module doc)."""

    name = "runs.parquet"

    def __init__(self, folder: Path, param_types: dict):
        try:
            import pyarrow.parquet  # noqa: F401  (only to fail early with a clear message)
        except ImportError:
            raise StoreError("--format parquet needs pyarrow: pip install pyarrow (or use CSV, the default)") from None
        self.path = Path(folder) / self.name
        self.parts = Path(folder) / "runs.parts"
        self.param_types = dict(param_types)
        self.columns: list[str] | None = None

    def _part_files(self):
        return sorted(self.parts.glob("part-*.parquet")) if self.parts.exists() else []

    def done(self, total: int) -> np.ndarray:
        import pyarrow.parquet as pq

        done = np.zeros(total, dtype=bool)
        if self.parts.exists():
            for tmp in self.parts.glob("*.tmp"):
                tmp.unlink()  # a part whose write was cut short
        if self.path.exists():
            for f in self._part_files():
                f.unlink()  # left over from a join that was cut short after runs.parquet was complete
        files = [self.path] if self.path.exists() else self._part_files()
        for f in files:
            runs = pq.read_table(f, columns=["run"]).column("run").to_numpy()
            if runs.size and (runs.min() < 0 or runs.max() >= total):
                raise StoreError(f"{f}: holds runs outside 0..{total - 1}; move it away to start over")
            done[runs] = True
            if self.columns is None:
                self.columns = pq.read_schema(f).names
        return done

    def _schema(self, columns):
        import pyarrow as pa

        kinds = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}
        return pa.schema([(c, kinds[column_type(c, self.param_types)]) for c in columns])

    def append(self, rows: list[dict]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not rows:
            return
        if self.columns is None:
            self.columns = list(rows[0])
        elif list(rows[0]) != self.columns:
            raise StoreError(f"{self.parts}: its columns are not those of the rows flown now; use another --out")
        self.parts.mkdir(exist_ok=True)
        data = {c: [cast(r[c], column_type(c, self.param_types)) for r in rows] for c in self.columns}
        table = pa.table(data, schema=self._schema(self.columns))
        final = self.parts / f"part-{rows[0]['run']:012d}.parquet"
        tmp = final.with_suffix(".parquet.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, final)

    def finish(self) -> None:
        """Join the parts, in run order, into runs.parquet (one row group per part)."""
        import pyarrow.parquet as pq

        files = self._part_files()
        if not files:
            return
        tmp = self.path.with_suffix(".parquet.tmp")
        last = -1
        with pq.ParquetWriter(tmp, self._schema(self.columns)) as writer:
            for f in files:
                table = pq.read_table(f)
                runs = table.column("run").to_numpy()
                if runs[0] <= last or np.any(np.diff(runs) <= 0):
                    raise StoreError(f"{self.parts}: parts overlap in run order; move the folder away to start over")
                last = int(runs[-1])
                writer.write_table(table)
        os.replace(tmp, self.path)
        for f in files:
            f.unlink()
        self.parts.rmdir()

    def rows(self, columns=None):
        import pyarrow.parquet as pq

        files = [self.path] if self.path.exists() else self._part_files()
        for f in files:
            pf = pq.ParquetFile(f)
            for batch in pf.iter_batches(batch_size=4096, columns=list(columns) if columns else None):
                yield from batch.to_pylist()


STORES = {"csv": CsvStore, "parquet": ParquetStore}
