"""The JUnit XML of ``hil test``, written with junitparser: one testsuite per config, one
testcase per check (a failure carries the measured value and the bound), and an error
testcase for a config that could not run."""

from __future__ import annotations

from pathlib import Path

from junitparser import Error, Failure, JUnitXml, TestCase, TestSuite


def write_junit(path: str | Path, results) -> Path:
    """``results``: the :class:`~io_bridge.hiltest.run.ConfigResult` of every config, in order."""
    xml = JUnitXml(name="hil test")
    for r in results:
        suite = TestSuite(r.name)
        for key, value in (("config", str(r.config)), ("log", str(r.log or "")), ("status", r.status)):
            suite.add_property(key, value)
        if r.error is not None:
            case = TestCase("the run", classname=r.name)
            case.result = [Error(r.error)]
            suite.add_testcase(case)
        for v in r.verdicts:
            case = TestCase(v.check.name, classname=r.name, time=r.wall_time / max(len(r.verdicts), 1))
            if not v.passed:
                case.result = [Failure(v.message)]
            else:
                case.system_out = v.message
            suite.add_testcase(case)
        xml.add_testsuite(suite)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    xml.write(str(path), pretty=True)
    return path
