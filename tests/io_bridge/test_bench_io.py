"""``hil bench io`` as a user runs it: the numpy reference and the compiled chain of both
plants timed in one run, the compiled one the cheaper."""

import re

from testkit import hil


def test_bench_io_times_both_chains_and_the_compiled_one_is_cheaper():
    done = hil("bench", "io", "--steps", "400")
    assert done.returncode == 0, done.stderr
    print(done.stdout)
    p50 = {(plant, chain): float(a) for plant, chain, a in
           re.findall(r"^\| (stewart|arm) \| (numpy|compiled) \| ([\d.]+) / [\d.]+ \|", done.stdout, re.M)}
    assert set(p50) == {(p, c) for p in ("stewart", "arm") for c in ("numpy", "compiled")}, done.stdout
    for plant in ("stewart", "arm"):  # about 4-7x at p50 on a 2-core VM; the two take turns under the same load
        assert p50[(plant, "compiled")] < p50[(plant, "numpy")], done.stdout
