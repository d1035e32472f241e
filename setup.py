"""Install-time builds: the plant FMUs from C (plant_fmu/build.py), the bundled example of a
user's FMU packaged by pythonfmu (plant_fmu/examples.py), the compiled C of the controller
side (the MicroLabBox I/O chain, controller_service/microlabbox/build.py, and the CT
controller's tick, controller_service/controllers/native/build.py) and the protobuf modules of
the wire protocol and the log (controller_service/protocol/codegen.py)."""

import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

sys.path.insert(0, str(Path(__file__).parent))

PROTOS = ("controller_service/protocol/wire.proto", "io_bridge/log/log.proto")


class BuildPyWithFMUs(build_py):
    def run(self):
        from controller_service.controllers.native.build import build as build_ct
        from controller_service.microlabbox.build import build as build_io_chain
        from controller_service.protocol.codegen import generate
        from plant_fmu.build import build_all
        from plant_fmu.examples import build_examples

        root = Path(__file__).parent if getattr(self, "editable_mode", False) else Path(self.build_lib)
        for proto in PROTOS:
            generate(proto, root)
        super().run()
        for fmu in build_all(root / "plant_fmu" / "build"):
            print(f"built {fmu}")
        for fmu in build_examples(Path(__file__).parent / "hil_configs" / "fmus", root / "hil_configs" / "fmus"):
            print(f"built {fmu}")
        print(f"built {build_io_chain(root / 'controller_service' / 'microlabbox' / 'build')}")
        print(f"built {build_ct(root / 'controller_service' / 'controllers' / 'native' / 'build')}")


setup(cmdclass={"build_py": BuildPyWithFMUs})
