"""A live run: watched, tuned and swapped while its loop runs, by a holder of its operator
credentials (``registry.py``: where a run leaves them for its user; ``client.py``: the Python
API, ``connect(run_id)``, which ``hil tune``, ``hil swap`` and ``hil status`` use;
``control.py``: the bridge's side, requests applied at tick boundaries; ``tuning.py``: what a
key may change; ``swap.py``: a controller taking over; ``view.py``: the live view in rerun)."""
