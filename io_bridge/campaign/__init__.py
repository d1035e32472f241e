"""``hil campaign``: many lockstep runs of one sweep on Ray, into one results table and a report.

- :mod:`.spec`: the campaign file and its points (grid, zip, draw, repeats), every point
  checked with the run's own checks before anything starts;
- :mod:`.execute`: the points as Ray tasks, local on loopback or on a cluster, each log sent
  back as bytes;
- :mod:`.results`: the table (results.parquet, results.csv), one row per run;
- :mod:`.progress`: the progress bar;
- :mod:`.report`: report.md with the summary table and the plots;
- :mod:`.driver`: the command, from the file to the report.
"""
