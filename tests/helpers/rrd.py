"""A rerun recording (.rrd) read back with rerun's own chunk reader."""

from __future__ import annotations


def read_rrd(path):
    """{entity path: [(cpi or None, {column: value}), ...]} with rerun.chunk.RrdReader."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        rb = chunk.to_record_batch()
        cols = [n for n in rb.schema.names if ':' in n]
        cpis = rb.column('cpi').to_pylist() if 'cpi' in rb.schema.names else [None] * rb.num_rows
        data = {c: rb.column(c).to_pylist() for c in cols}
        for i in range(rb.num_rows):
            out.setdefault(chunk.entity_path, []).append(
                (cpis[i], {c: data[c][i] for c in cols if data[c][i] is not None})
            )
    return out
