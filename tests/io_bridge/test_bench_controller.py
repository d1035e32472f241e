"""``hil bench controller`` as a user runs it (a shorter run): every variant of stewart-ct
timed under both backends, the compiled tick the cheaper, and every lockstep run completed."""

import re

from testkit import hil


def test_bench_controller_times_every_variant_and_the_compiled_tick_is_cheaper():
    done = hil("bench", "controller", "--duration", "1.5")
    print(done.stdout)
    assert done.returncode == 0, done.stderr
    rows = re.findall(r"^\| ([^|]+?) \| ([\d.]+) / [\d.]+, .*? \| ([\d.]+) / [\d.]+, .*? \| [\d.]+ / [\d.]+ \| "
                      r"[\d.]+x real time \|$", done.stdout, re.M)
    assert [name for name, _, _ in rows] == ["plain CT (the seed's law)", 'velocity_estimator = "observer"',
                                             'payload = "adaptive"', "observer + adaptive",
                                             'payload and friction_compensation = "adaptive"'], done.stdout
    for name, numpy_p50, compiled_p50 in rows:  # about 20x for plain CT; the observer stays Python
        assert float(compiled_p50) < float(numpy_p50), name
    assert re.search(r'^\| plain CT, backend = "numpy" \| - \| - \| [\d.]+ / [\d.]+ \| [\d.]+x real time \|$',
                     done.stdout, re.M), done.stdout
