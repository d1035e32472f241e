"""After a run, from its log alone: ``metrics`` (Table 7.6 layout), ``runinfo`` (status,
timing, events), ``review`` (a rerun recording), ``report`` (figures and report.md) and
``compare`` (runs side by side with the seed's rows)."""
