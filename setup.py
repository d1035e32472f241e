"""Compile the plant FMUs from C at install time (see plant_fmu/build.py)."""

import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

sys.path.insert(0, str(Path(__file__).parent))


class BuildPyWithFMUs(build_py):
    def run(self):
        from plant_fmu.build import build_all

        super().run()
        targets = [Path(self.build_lib) / "plant_fmu" / "build"]
        if getattr(self, "editable_mode", False):
            targets = [Path(__file__).parent / "plant_fmu" / "build"]
        for target in targets:
            for fmu in build_all(target):
                print(f"built {fmu}")


setup(cmdclass={"build_py": BuildPyWithFMUs})
