"""Regenerate flowplan/data/womd/proto/womd.desc from womd.proto.

Needs grpcio-tools (a dev extra): ``pip install -e .[dev]``. The descriptor
set is committed so that users need only the ``protobuf`` runtime; a test
checks it matches the .proto.
"""

from __future__ import annotations

import sys
from pathlib import Path

PROTO_DIR = Path(__file__).resolve().parents[1] / "flowplan" / "data" / "womd" / "proto"


def build(out: Path) -> None:
    from grpc_tools import protoc

    rc = protoc.main(["protoc", f"-I{PROTO_DIR}", f"--descriptor_set_out={out}", str(PROTO_DIR / "womd.proto")])
    if rc != 0:
        raise SystemExit(f"protoc failed with exit code {rc}")


if __name__ == "__main__":
    build(Path(sys.argv[1]) if len(sys.argv) > 1 else PROTO_DIR / "womd.desc")
    print("wrote descriptor set")
