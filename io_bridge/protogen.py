"""Generate the Python protobuf modules of the project at install time.

``wire_pb2.py`` (io_bridge/wire.proto, the zenoh wire protocol) and ``log_pb2.py``
(io_bridge/log.proto, log-only messages) are build products, never committed.
setup.py's ``build_py`` calls :func:`generate` with the package's output directory
(``build/lib/io_bridge`` for a wheel, the source ``io_bridge/`` for an editable install).
By hand::

    python -m io_bridge.protogen            # writes next to the .proto files
    python -m io_bridge.protogen OUT_DIR

The compiler is grpcio-tools' bundled protoc (``grpc_tools.protoc``), nothing else: if
grpcio-tools is missing this raises :class:`ProtogenError` saying how to install it.

The .proto files are compiled with the directory *above* ``io_bridge/`` on the include
path, so their descriptor names are ``io_bridge/wire.proto`` and ``io_bridge/log.proto``.
That keeps them clear of any other library's ``wire.proto`` in protobuf's global
descriptor pool, and an ``import "io_bridge/wire.proto";`` between them would generate
``from io_bridge import wire_pb2``, which resolves inside the package.

Gencode/runtime compatibility: protobuf's Python runtime refuses gencode from a newer
protoc than itself.  grpcio-tools 1.85.x bundles protoc 35.x (gencode 7.35.x) and itself
requires ``protobuf>=7.35.1,<8``, so pinning ``grpcio-tools~=1.85.0`` both in
``[build-system] requires`` and in the dependencies keeps the build's gencode no newer than
the installed runtime.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

PACKAGE = "io_bridge"
PROTO_DIR = Path(__file__).resolve().parent
PROTO_FILES = ("wire.proto", "log.proto")
INSTALL_HINT = "pip install 'grpcio-tools~=1.85.0'"


class ProtogenError(RuntimeError):
    """Code generation failed (grpcio-tools missing, or protoc rejected a .proto file)."""


def _grpc_tools_include() -> Path:
    try:
        import grpc_tools  # noqa: F401  (only to locate it and its bundled well-known protos)
        import grpc_tools.protoc  # noqa: F401
    except ImportError as exc:
        raise ProtogenError(
            "grpcio-tools is required to generate io_bridge/wire_pb2.py and "
            f"io_bridge/log_pb2.py from the .proto files, and it is not importable ({exc}). "
            f"Install it ({INSTALL_HINT}) or reinstall the project (pip install -e .), "
            "which lists it in [build-system] requires."
        ) from exc
    return Path(grpc_tools.__file__).resolve().parent / "_proto"


def generate(out_dir: str | os.PathLike | None = None, *, pyi: bool = True) -> list[Path]:
    """Compile wire.proto and log.proto into ``out_dir`` (default: next to the .proto files).

    Returns the paths written: ``wire_pb2.py``, ``log_pb2.py`` and, with ``pyi``, their
    ``.pyi`` stubs.  Files are written to a temporary directory first and moved into place,
    so an interrupted build never leaves a half-written module.
    """
    out = Path(out_dir) if out_dir is not None else PROTO_DIR
    out.mkdir(parents=True, exist_ok=True)
    include = _grpc_tools_include()
    for name in PROTO_FILES:
        if not (PROTO_DIR / name).is_file():
            raise ProtogenError(f"missing protocol file {PROTO_DIR / name}")

    with tempfile.TemporaryDirectory(prefix="hil-protogen-") as tmp:
        tmp_path = Path(tmp)
        cmd = [
            sys.executable, "-m", "grpc_tools.protoc",
            f"--proto_path={PROTO_DIR.parent}",
            f"--proto_path={include}",
            f"--python_out={tmp_path}",
        ]
        if pyi:
            cmd.append(f"--pyi_out={tmp_path}")
        cmd += [str(PROTO_DIR / name) for name in PROTO_FILES]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise ProtogenError(
                f"protoc failed (exit {proc.returncode}) on {', '.join(PROTO_FILES)}:\n"
                f"{proc.stderr.strip() or proc.stdout.strip()}"
            )
        written = []
        for name in PROTO_FILES:
            stem = Path(name).stem + "_pb2"
            for suffix in (".py", ".pyi") if pyi else (".py",):
                src = tmp_path / PACKAGE / (stem + suffix)
                if not src.is_file():
                    raise ProtogenError(f"protoc did not produce {src.name}")
                dst = out / (stem + suffix)
                staged = out / (stem + suffix + ".tmp")
                shutil.copyfile(src, staged)
                os.replace(staged, dst)
                written.append(dst)
    return written


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) > 1 or (args and args[0] in ("-h", "--help")):
        print("usage: python -m io_bridge.protogen [OUT_DIR]", file=sys.stderr)
        return 2
    try:
        for path in generate(args[0] if args else None):
            print(f"generated {path}")
    except ProtogenError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
