"""Regenerate bus/generated/ from bus/proto/ (needs the `dev` extra: grpcio-tools).

Foxglove's schema package ships only generated Python, not .proto sources, so the imported foxglove files are
handed to protoc as a descriptor set built from the installed package. The generated import
`from foxglove import X_pb2` is rewritten to `from foxglove_schemas_protobuf import X_pb2` (the `foxglove`
module name belongs to foxglove-sdk).

    python -m bus.regenerate          # writes bus/generated/
    python -m bus.regenerate --check  # exit 1 if the committed code is stale
"""
from __future__ import annotations

import argparse
import ast
import difflib
import importlib
import pathlib
import re
import sys
import tempfile

from google.protobuf import descriptor_pb2

HERE = pathlib.Path(__file__).resolve().parent
PROTO_DIR = HERE / "proto"
OUT_DIR = HERE / "generated"
FOXGLOVE_IMPORTS = ("RawImage", "Pose", "Vector3", "Quaternion")


def _foxglove_descriptor_set(path: pathlib.Path) -> None:
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(file_desc) -> None:
        if file_desc.name in seen:
            return
        for dep in file_desc.dependencies:
            add(dep)
        seen.add(file_desc.name)
        fdp = descriptor_pb2.FileDescriptorProto()
        file_desc.CopyToProto(fdp)
        fds.file.append(fdp)

    for name in FOXGLOVE_IMPORTS:
        add(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2").DESCRIPTOR)
    path.write_bytes(fds.SerializeToString())


def generate(out_dir: pathlib.Path) -> None:
    from grpc_tools import protoc  # dev extra

    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        ds = pathlib.Path(tmp) / "foxglove.desc"
        _foxglove_descriptor_set(ds)
        protos = sorted(str(p.relative_to(PROTO_DIR)) for p in PROTO_DIR.rglob("*.proto"))
        rc = protoc.main(["protoc", f"--proto_path={PROTO_DIR}", f"--descriptor_set_in={ds}",
                          f"--python_out={out_dir}", f"--pyi_out={out_dir}", *protos])
        if rc != 0:
            raise SystemExit(f"protoc failed with exit code {rc}")
    for f in list(out_dir.rglob("*_pb2.py")) + list(out_dir.rglob("*_pb2.pyi")):
        text = f.read_text()
        text = re.sub(r"^from foxglove import (\w+_pb2)", r"from foxglove_schemas_protobuf import \1", text, flags=re.M)
        # generated modules import each other absolutely ("from blightscout import x_pb2"); make it package-local
        text = re.sub(r"^from blightscout import (\w+_pb2)", r"from bus.generated.blightscout import \1", text, flags=re.M)
        f.write_text(text)
    for d in [out_dir, *[p for p in out_dir.rglob("*") if p.is_dir()]]:
        init = d / "__init__.py"
        if not init.exists():
            init.write_text("")


def _files(root: pathlib.Path) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text() for p in root.rglob("*_pb2.py*")}


def _meaning(name: str, text: str):
    """What a generated file means, for comparison: a ``_pb2.py`` is its FileDescriptorProto (the wire
    contract, parsed from the serialized descriptor it embeds) and its import lines (they must load); a
    ``.pyi`` stub is its text (protoc's deterministic output, no numbers). Header comments such as protoc's
    version stamp are not part of the meaning."""
    if not name.endswith("_pb2.py"):
        return text
    m = re.search(r"AddSerializedFile\((b'(?:[^'\\]|\\.)*')\)", text)
    if m is None:
        return text
    fdp = descriptor_pb2.FileDescriptorProto.FromString(ast.literal_eval(m.group(1)))
    imports = tuple(line for line in text.splitlines() if line.startswith(("from ", "import ")))
    return fdp, imports


def check() -> list[str]:
    """Names of generated files whose meaning differs from what the .proto files produce now (empty when
    current): the message descriptors and imports of each ``_pb2.py``, the text of each ``.pyi``."""
    with tempfile.TemporaryDirectory() as tmp:
        fresh = pathlib.Path(tmp)
        generate(fresh)
        new, old = _files(fresh), _files(OUT_DIR)
    stale = sorted(k for k in set(new) | set(old)
                   if k not in new or k not in old or _meaning(k, new[k]) != _meaning(k, old[k]))
    for k in stale:
        sys.stderr.writelines(difflib.unified_diff(old.get(k, "").splitlines(True), new.get(k, "").splitlines(True),
                                                   f"committed/{k}", f"fresh/{k}", n=1))
    return stale


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="fail if bus/generated is stale")
    a = ap.parse_args()
    if a.check:
        stale = check()
        if stale:
            print("stale generated code: " + ", ".join(stale) + " (run python -m bus.regenerate)")
            return 1
        print("bus/generated is current")
        return 0
    generate(OUT_DIR)
    print(f"wrote {OUT_DIR}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
