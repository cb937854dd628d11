"""RIHS01 type hashes with ROS 2's own tools (rosidl_adapter, rosidl_generator_type_description from the
ROS 2 Jazzy wheels), for message types given as .msg text: run in the ROS 2 venv, reads {type: text} as JSON
on stdin, prints {type: "RIHS01_..."}.  The types' own packages are built here in a temporary tree; their
dependencies (std_msgs, geometry_msgs, ...) come from the installed packages' type descriptions."""

import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from rosidl_adapter.msg import convert_msg_to_idl
from rosidl_generator_type_description import generate_type_hash


def main() -> None:
    types = json.load(sys.stdin)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        by_pkg: dict[str, list[str]] = {}
        for msgtype, text in types.items():
            pkg, _, name = msgtype.split("/")
            (root / pkg / "msg").mkdir(parents=True, exist_ok=True)
            (root / pkg / "msg" / f"{name}.msg").write_text(text)
            by_pkg.setdefault(pkg, []).append(name)
        includes = []
        for dep in ("std_msgs", "builtin_interfaces", "geometry_msgs", "sensor_msgs"):
            share = Path(sys.prefix) / "share" / dep  # the wheels' prefix (no AMENT_PREFIX_PATH needed)
            with contextlib.suppress(Exception):
                share = Path(get_package_share_directory(dep))
            includes.append(f"{dep}:{share}")
        for pkg in by_pkg:  # a package's types may use another's of this set
            includes.append(f"{pkg}:{root / 'out' / pkg}")
        for pkg, names in sorted(by_pkg.items(), key=lambda kv: kv[0] != "geographic_msgs"):
            idl_dir = root / "idl" / pkg
            (idl_dir / "msg").mkdir(parents=True, exist_ok=True)
            with contextlib.redirect_stdout(io.StringIO()):
                for name in names:
                    convert_msg_to_idl(root / pkg, pkg, Path("msg") / f"{name}.msg", idl_dir / "msg")
            args = {
                "package_name": pkg,
                "output_dir": str(root / "out" / pkg),
                "idl_tuples": [f"{idl_dir}:msg/{name}.idl" for name in names],
                "include_paths": includes,
            }
            (root / f"{pkg}.json").write_text(json.dumps(args))
            for path in generate_type_hash(str(root / f"{pkg}.json")):
                data = json.loads(Path(path).read_text())
                for h in data["type_hashes"]:
                    if h["type_name"] == data["type_description_msg"]["type_description"]["type_name"]:
                        out[h["type_name"]] = h["hash_string"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
