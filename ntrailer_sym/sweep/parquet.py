"""Convert a results CSV to Parquet: ``python parquet.py SRC.csv DST.parquet STRING_COLUMNS``.

Run as a script in a child process by ``results.write_parquet`` (stdlib and pyarrow only,
no package imports, so it starts fast).  Complete rows only; the named columns are typed as
strings, the others by pyarrow's CSV inference.  Exit 0 written, 3 nothing to convert.
"""

from __future__ import annotations

import csv
import io
import os
import sys


def convert(src: str, dst: str, strings: list[str]) -> bool:
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    with open(src, encoding="utf-8", errors="replace", newline="") as f:
        text = f.read()
    lines = text.split("\n")[:-1]  # the last element is '' or a line cut short
    if not lines:
        return False
    header = next(csv.reader([lines[0]]))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(cells for cells in csv.reader(lines[1:]) if len(cells) == len(header) and cells[0])
    types = {c: pa.string() for c in strings if c in header}
    table = pacsv.read_csv(io.BytesIO(buf.getvalue().encode()),
                           read_options=pacsv.ReadOptions(use_threads=False),
                           convert_options=pacsv.ConvertOptions(column_types=types))
    tmp = dst + ".tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, dst)
    return True


if __name__ == "__main__":
    src_, dst_, names = sys.argv[1], sys.argv[2], sys.argv[3]
    sys.exit(0 if convert(src_, dst_, [c for c in names.split(",") if c]) else 3)
