"""``hil test`` and ``hil check``: a run's checks as verdicts CI reads (``run.py``: each
config run and checked; ``check.py``: an existing log checked; ``junit.py``: the JUnit XML;
``table.py``: the printed table)."""
