"""Install-time builds: the plant FMUs from C (plant_fmu/build.py) and the protobuf
modules of the wire protocol and the log (io_bridge/protogen.py)."""

import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

sys.path.insert(0, str(Path(__file__).parent))


class BuildPyWithFMUs(build_py):
    def run(self):
        from io_bridge.protogen import generate
        from plant_fmu.build import build_all

        root = Path(__file__).parent if getattr(self, "editable_mode", False) else Path(self.build_lib)
        generate(root / "io_bridge")
        super().run()
        for fmu in build_all(root / "plant_fmu" / "build"):
            print(f"built {fmu}")


setup(cmdclass={"build_py": BuildPyWithFMUs})
