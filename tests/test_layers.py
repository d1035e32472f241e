"""The one-way layering (io_bridge -> controller_service -> plant_fmu, and io_bridge's own
layers: commands, run, analysis, log, config) holds, checked by import-linter's contracts in
pyproject.toml, and a forbidden import added to a copy of the tree breaks them."""

import shutil
import subprocess
import sys
from pathlib import Path

from testkit import ROOT

PACKAGES = ("io_bridge", "controller_service", "plant_fmu", "hil_configs")
LINT = [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
        "sys.exit(lint_imports_command())"]


def lint(tree: Path) -> subprocess.CompletedProcess:
    return subprocess.run(LINT, cwd=tree, capture_output=True, text=True, env={"PYTHONPATH": str(tree)})


def test_the_contracts_hold():
    done = lint(ROOT)
    print(done.stdout)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "3 kept, 0 broken" in done.stdout


def test_a_forbidden_import_breaks_them(tmp_path):
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("build", "__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    plants = tmp_path / "plant_fmu" / "plants.py"
    plants.write_text(plants.read_text() + "\nfrom controller_service import trajectories  # forbidden\n")
    node = tmp_path / "controller_service" / "node.py"
    node.write_text(node.read_text() + "\nfrom io_bridge import errors  # forbidden\n")
    rundata = tmp_path / "io_bridge" / "log" / "rundata.py"
    rundata.write_text(rundata.read_text() + "\nfrom io_bridge.run import rig  # forbidden: the log below the run\n")
    done = lint(tmp_path)
    print(done.stdout)
    assert done.returncode == 1
    assert "Dependencies run one way" in done.stdout and "BROKEN" in done.stdout
    assert "plant_fmu.plants -> controller_service.trajectories" in done.stdout
    assert "controller_service.node -> io_bridge.errors" in done.stdout
    assert "io_bridge's own layers" in done.stdout and "io_bridge.log.rundata -> io_bridge.run.rig" in done.stdout
