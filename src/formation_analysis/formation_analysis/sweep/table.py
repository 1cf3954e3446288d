"""The results table of a sweep: its columns (type, unit, meaning), the CSV and the Parquet file.

The CSV text is the canonical form of a row (``dict[str, str]``, numbers written with 6
significant digits): rows are appended to ``results.csv`` as cases come back, a resumed sweep
reads them back from it, and the finished table is rewritten sorted by case id, so the same spec
and seeds give a byte-identical CSV whichever engine ran the cases and however often the sweep
was interrupted. ``results.parquet`` is the same table with column types, built from the CSV
text (so it too is identical), with each column's unit and meaning in its field metadata and the
whole column list, the spec's name and fingerprint in the schema metadata (key ``formation.sweep``).

Empty CSV fields: a float left empty in a case that ran is NaN in Parquet (``converge_time_s``:
F never stayed below the threshold); every result field of a failed case (``error`` set) is
null.
"""

from __future__ import annotations

import csv
import json
import math
import os
import pathlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

RESULTS_FILE = 'results.csv'
PARQUET_FILE = 'results.parquet'
FINGERPRINT_FILE = 'sweep_spec.json'
ERRORS_FILE = 'errors.txt'
PARQUET_METADATA_KEY = 'formation.sweep'


@dataclass(frozen=True)
class Column:
    """One column of the table.

    Attributes:
        name: CSV header / Parquet field name.
        type: ``'int64'``, ``'float64'``, ``'bool'`` or ``'string'``.
        unit: SI unit (``'m'``, ``'s'``, ``'m^4'``), ``'1'`` for a dimensionless number, ``''`` for
            labels, flags and indices.
        description: what the value is.
        parameter: a case parameter (known before the case runs, filled for failed cases too).
    """

    name: str
    type: str
    unit: str
    description: str
    parameter: bool = False


SCHEMA = (
    Column('case_id', 'int64', '', 'position of the case in the enumeration (the sort key)', True),
    Column('scenario', 'string', '', 'base scenario (name in the spec)', True),
    Column('profile', 'string', '', 'range profile (name in the spec)', True),
    Column('law', 'string', '', 'coordination law (name in the spec)', True),
    Column('law_type', 'string', '', 'law type: gradient or social_potential', True),
    Column('delta_over_size', 'float64', '1', 'sensing range delta / formation size (times the profile factor)',
           True),
    Column('delta_m', 'float64', 'm', 'sensing range delta (before the profile factor)', True),
    Column('spread', 'float64', '1', 'initial spread / formation size', True),
    Column('spread_m', 'float64', 'm', 'initial spread: start noise std (or disc radius)', True),
    Column('sample', 'int64', '', 'random sample index (-1 on a grid)', True),
    Column('seed_index', 'int64', '', "which of the point's seeds", True),
    Column('certificate_holds', 'bool', '', "Section 3.1's condition held at the start"),
    Column('certificate_margin_m', 'float64', 'm', "smallest per-pair margin of Section 3.1's condition"),
    Column('initial_class', 'string', '', 'sensing-graph class at t = 0'),
    Column('final_class', 'string', '', 'sensing-graph class at the end'),
    Column('always_global', 'bool', '', 'the class was global at every tick'),
    Column('formation_value_start', 'float64', 'm^4', 'F of the references at t = 0 (eq. 1)'),
    Column('formation_value_end', 'float64', 'm^4', 'F of the references at the end (eq. 1)'),
    Column('converge_time_s', 'float64', 's', 'time after which F <= threshold * F(0) for good (NaN: never)'),
    Column('start_min_distance_m', 'float64', 'm', 'closest robot pair at t = 0'),
    Column('min_distance_m', 'float64', 'm', 'closest robot pair over the run'),
    Column('safety_radius_m', 'float64', 'm', "the collision barrier's D (NaN: no barrier)"),
    Column('safety_held_s', 'float64', 's', 'time the barrier changed some robot\'s command, summed over the robots '
           '(NaN: no barrier)'),
    Column('duration_s', 'float64', 's', 'simulated time'),
    Column('error', 'string', '', "why the case failed ('' when it ran)"),
)

#: Columns of ``results.csv``, in order.
COLUMNS = tuple(c.name for c in SCHEMA)
_ARROW_TYPES = {'int64': pa.int64(), 'float64': pa.float64(), 'bool': pa.bool_(), 'string': pa.string()}


def format_value(value: Any) -> str:
    """A value as CSV text: ``true``/``false``, floats with 6 significant digits, NaN as ''."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return '' if math.isnan(value) else format(value, '.6g')
    return str(value)


def parse_value(text: str, column: Column, failed: bool) -> Any:
    """CSV text back to a typed value (None for an empty field of a failed case or a non-float)."""
    if column.type == 'string':
        return text
    if text == '':
        return float('nan') if column.type == 'float64' and not failed else None
    if column.type == 'int64':
        return int(text)
    if column.type == 'float64':
        return float(text)
    if text not in ('true', 'false'):
        raise ValueError(f'column {column.name}: a bool must be true or false, got {text!r}')
    return text == 'true'


class SweepTableError(ValueError):
    """A file that should be a sweep table is not one; the message names the file and what is wrong."""


def read_results(path: str | os.PathLike) -> list[dict[str, str]]:
    """The complete rows of a results table (a row cut off by an interruption is left out).

    Raises:
        SweepTableError: the file is not a results table with :data:`COLUMNS`.
    """
    path = pathlib.Path(path)
    if not path.exists():
        return []
    lines = path.read_text(encoding='utf-8').split('\n')
    lines = lines[:-1]              # the text after the last newline: '' or a row cut off mid-write
    if not lines:
        return []
    reader = csv.reader(lines)
    header = next(reader)
    if tuple(header) != COLUMNS:
        raise SweepTableError(f'{path}: not a sweep results table of this version (columns {header}, '
                              f'expected {list(COLUMNS)})')
    return [dict(zip(COLUMNS, fields)) for fields in reader if len(fields) == len(COLUMNS) and fields[0].isdigit()]


def sorted_rows(rows: Iterable[dict[str, str]]) -> list[dict[str, str]]:
    """Rows by case id."""
    return sorted(rows, key=lambda r: int(r['case_id']))


def write_csv(path: pathlib.Path, rows: Sequence[dict[str, str]]) -> None:
    """Write the whole table, sorted by case id (atomically: a temporary file, then rename)."""
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow(COLUMNS)
        for row in sorted_rows(rows):
            writer.writerow([row[k] for k in COLUMNS])
    os.replace(tmp, path)


class RowAppender:
    """Append rows to an existing CSV table, flushed one by one (a crash loses at most a partial
    row, which :func:`read_results` drops)."""

    def __init__(self, path: pathlib.Path) -> None:
        self._stream = open(path, 'a', newline='', encoding='utf-8')
        self._writer = csv.writer(self._stream, lineterminator='\n')

    def append(self, row: dict[str, str]) -> None:
        self._writer.writerow([row[k] for k in COLUMNS])
        self._stream.flush()

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> RowAppender:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def arrow_schema(name: str = '', fingerprint: str = '') -> pa.Schema:
    """The Parquet schema: typed fields with ``unit`` and ``description`` metadata; the schema's
    ``formation.sweep`` metadata holds ``{"sweep", "fingerprint", "columns": {name: {type, unit,
    description}}}`` as JSON."""
    fields = [pa.field(c.name, _ARROW_TYPES[c.type], nullable=True,
                       metadata={'unit': c.unit, 'description': c.description}) for c in SCHEMA]
    meta = {'sweep': name, 'fingerprint': fingerprint,
            'columns': {c.name: {'type': c.type, 'unit': c.unit, 'description': c.description} for c in SCHEMA}}
    return pa.schema(fields, metadata={PARQUET_METADATA_KEY: json.dumps(meta, sort_keys=True)})


def arrow_table(rows: Sequence[dict[str, str]], name: str = '', fingerprint: str = '') -> pa.Table:
    """The rows (CSV text) as a typed :class:`pyarrow.Table`, sorted by case id."""
    rows = sorted_rows(rows)
    schema = arrow_schema(name, fingerprint)
    failed = [bool(r['error']) for r in rows]
    arrays = [pa.array([parse_value(r[c.name], c, f) for r, f in zip(rows, failed)], type=_ARROW_TYPES[c.type])
              for c in SCHEMA]
    return pa.Table.from_arrays(arrays, schema=schema)


def write_parquet(path: pathlib.Path, rows: Sequence[dict[str, str]], name: str = '', fingerprint: str = '') -> None:
    """Write the rows as Parquet (atomically)."""
    tmp = path.with_name(path.name + '.tmp')
    pq.write_table(arrow_table(rows, name, fingerprint), tmp)
    os.replace(tmp, path)


def units(path: str | os.PathLike) -> dict[str, str]:
    """``{column: unit}`` from a Parquet table's field metadata."""
    schema = pq.read_schema(path)
    return {f.name: (f.metadata or {}).get(b'unit', b'').decode() for f in schema}
