"""The bundled test suite, ``hil test hil_configs/tests``, as a user runs it in the checkout
after the install: every check of every config passes, and its JUnit file, read back by junitparser,
has one testsuite per config and one passing testcase per check."""

import tomllib

from junitparser import JUnitXml
from testkit import CONFIGS, hil

from io_bridge.config.load import load_config


def test_the_bundled_suite_passes_and_its_junit_file_reads_back(tmp_path):
    configs = sorted((CONFIGS / "tests").glob("*.toml"))
    assert len(configs) >= 8
    done = hil("test", "hil_configs/tests", "--junit", str(tmp_path / "suite.xml"), "--out", str(tmp_path / "logs"),
               timeout=1800)
    print(done.stdout)
    assert done.returncode == 0, done.stdout + done.stderr
    xml = JUnitXml.fromfile(str(tmp_path / "suite.xml"))
    suites = {suite.name: suite for suite in xml}
    assert set(suites) == {p.stem for p in configs}
    for path in configs:
        checks = tomllib.loads(path.read_text())["check"]
        suite = suites[path.stem]
        assert suite.tests == len(checks) and suite.failures == 0 and suite.errors == 0, path.stem
        assert [case.name for case in suite] == [c["name"] for c in checks]
        assert all(case.is_passed for case in suite)
    assert len(list(tmp_path.joinpath("logs").glob("*.mcap"))) == len(configs)


def test_every_bundled_check_is_well_formed():
    """Each bundled config loads as its run will (its checks against its channel map and its
    references), with checks of names of their own."""
    for path in sorted((CONFIGS / "tests").glob("*.toml")):
        names = [c["name"] for c in load_config(path).to_dict()["check"]]
        assert names and len(set(names)) == len(names), path.stem
