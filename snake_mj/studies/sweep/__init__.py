"""Sweeps of the transfer envelope: many points of a design, on both plants, on all cores
or a Ray cluster, into one table, and the envelope report drawn from it.

- :mod:`.spec`: the sweep file, the design and its points;
- :mod:`.task`: one point on one plant -> one table row (what every worker runs);
- :mod:`.table`: rows streamed to disk as they finish, the Parquet and CSV tables, resume;
- :mod:`.columns`: every column of the table declared once, with its unit and meaning;
- :mod:`.executors`: local worker processes and Ray (each node's kernels warmed first), the
  same task either way;
- :mod:`.report`: ``envelope.md`` and its figures, from the table alone;
- :mod:`.engine`: :func:`run_sweep`, what ``snake-mj sweep`` calls.

Design notes and the file format: docs/sweeps.md.
"""
