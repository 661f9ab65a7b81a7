"""Generates rewardmux_worker/proto/ from ../proto with grpcio-tools, or checks that it is current.

    python generate_proto.py          # regenerate
    python generate_proto.py --check  # exit 1 when the committed files differ from fresh ones

The generated grpc module imports its messages as a top-level module; it is rewritten to a relative
import so the package needs no sys.path changes.
"""

import pathlib
import sys
import tempfile

from grpc_tools import protoc

HERE = pathlib.Path(__file__).resolve().parent
PROTO_ROOT = HERE.parent / "proto"
PROTO = "rewardmux/v1/rewardmux.proto"
OUT = HERE / "rewardmux_worker" / "proto"
FILES = ("rewardmux_pb2.py", "rewardmux_pb2_grpc.py")


def generate(dest: pathlib.Path) -> None:
    include = pathlib.Path(protoc.__file__).parent / "_proto"
    with tempfile.TemporaryDirectory() as tmp:
        args = ["protoc", f"-I{PROTO_ROOT}", f"-I{include}", f"--python_out={tmp}", f"--grpc_python_out={tmp}", PROTO]
        if protoc.main(args) != 0:
            raise SystemExit("protoc failed")
        generated = pathlib.Path(tmp) / "rewardmux" / "v1"
        for name in FILES:
            text = (generated / name).read_text()
            text = text.replace("from rewardmux.v1 import rewardmux_pb2 as", "from . import rewardmux_pb2 as")
            (dest / name).write_text(text)


def main() -> int:
    if "--check" not in sys.argv[1:]:
        generate(OUT)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        generate(pathlib.Path(tmp))
        stale = [n for n in FILES if (pathlib.Path(tmp) / n).read_text() != (OUT / n).read_text()]
    if stale:
        print(f"stale generated code: {', '.join(stale)}; run python/generate_proto.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
