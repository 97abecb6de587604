"""Partial pooling across runs (``janssen fit FILE... --pool NAME``, DESIGN.md §8).

The model is :mod:`janssen.models.pooling`; here is what runs it and reports it:
:mod:`.report` (each run's summary, the text table, the JSON, ``janssen check --pool``),
:mod:`.compare` (``--compare``: PSIS-LOO of complete, partial and no pooling, and
leave-one-run-out), :mod:`.figures` (the forest plot of ``--out``).
"""
