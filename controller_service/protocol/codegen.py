"""Generate the Python modules of the project's protobuf files at install time.

``wire_pb2.py`` (this folder's ``wire.proto``, the zenoh wire protocol) and ``log_pb2.py``
(``io_bridge/log/log.proto``, the log's own messages) are build products, never committed.
``setup.py``'s ``build_py`` calls :func:`generate` for each (into ``build/lib/...`` for a
wheel, the source tree for an editable install).  By hand::

    python -m controller_service.protocol.codegen [PROTO ...]   # default: the wire protocol

The compiler is grpcio-tools' bundled protoc (``grpc_tools.protoc``), nothing else: if
grpcio-tools is missing this raises :class:`ProtogenError` saying how to install it.

A ``.proto`` is compiled with the directory above the packages on the include path, so its
descriptor name is its path in the source tree (``controller_service/protocol/wire.proto``).
That keeps it clear of any other library's ``wire.proto`` in protobuf's global descriptor
pool.  Logs record their schemas, so a log whose schemas name another path (the first hil.v1
layout's io_bridge/wire.proto) still decodes.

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

SOURCE_ROOT = Path(__file__).resolve().parents[2]  # the directory holding the packages
WIRE_PROTO = "controller_service/protocol/wire.proto"
INSTALL_HINT = "pip install 'grpcio-tools~=1.85.0'"


class ProtogenError(RuntimeError):
    """Code generation failed (grpcio-tools missing, or protoc rejected a .proto file)."""


def _grpc_tools_include() -> Path:
    try:
        import grpc_tools.protoc  # noqa: F401  (only to locate it and its bundled well-known protos)
    except ImportError as exc:
        raise ProtogenError(
            f"grpcio-tools is required to generate the *_pb2.py modules from the .proto files, and it is "
            f"not importable ({exc}). Install it ({INSTALL_HINT}) or reinstall the project (pip install .), "
            "which lists it in [build-system] requires."
        ) from exc
    import grpc_tools

    return Path(grpc_tools.__file__).resolve().parent / "_proto"


def generate(proto: str, out_root: str | os.PathLike | None = None, *, pyi: bool = True) -> list[Path]:
    """Compile ``proto`` (a path under the source root, e.g. :data:`WIRE_PROTO`) into the same
    folder under ``out_root`` (default: the source root, i.e. next to the .proto file).

    Returns the paths written: ``<stem>_pb2.py`` and, with ``pyi``, its ``.pyi`` stub.  Files
    are written to a temporary directory first and moved into place, so an interrupted build
    never leaves a half-written module.
    """
    source = SOURCE_ROOT / proto
    if not source.is_file():
        raise ProtogenError(f"missing protocol file {source}")
    out = Path(out_root if out_root is not None else SOURCE_ROOT) / Path(proto).parent
    out.mkdir(parents=True, exist_ok=True)
    include = _grpc_tools_include()
    with tempfile.TemporaryDirectory(prefix="hil-protogen-") as tmp:
        cmd = [sys.executable, "-m", "grpc_tools.protoc", f"--proto_path={SOURCE_ROOT}", f"--proto_path={include}",
               f"--python_out={tmp}", *([f"--pyi_out={tmp}"] if pyi else []), str(source)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise ProtogenError(f"protoc failed (exit {proc.returncode}) on {proto}:\n"
                                f"{proc.stderr.strip() or proc.stdout.strip()}")
        written = []
        for suffix in (".py", ".pyi") if pyi else (".py",):
            name = Path(proto).stem + "_pb2" + suffix
            produced = Path(tmp) / Path(proto).parent / name
            if not produced.is_file():
                raise ProtogenError(f"protoc did not produce {name}")
            staged = out / (name + ".tmp")
            shutil.copyfile(produced, staged)
            os.replace(staged, out / name)
            written.append(out / name)
    return written


def main(argv: list[str] | None = None) -> int:
    protos = sys.argv[1:] if argv is None else argv
    if protos and protos[0] in ("-h", "--help"):
        print("usage: python -m controller_service.protocol.codegen [PROTO ...]", file=sys.stderr)
        return 2
    try:
        for proto in protos or [WIRE_PROTO]:
            for path in generate(proto):
                print(f"generated {path}")
    except ProtogenError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
