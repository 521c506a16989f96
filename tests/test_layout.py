"""Who may import whom (the README's "Layout"): checked on the source, so that a convenient
import across the layers fails here rather than in a user's install."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OURS = {"suction_data", "sim_collect", "suction_train", "suction_loop", "cli"}
FORMAT_LIBS = {
    "numpy",
    "cv2",
    "pyarrow",
    "mcap",
    "mcap_ros2",
    "zstandard",
    "google",
    "foxglove_schemas_protobuf",
}
#: Per package: the packages of ours and the third-party ones it may import (the standard library
#: is always allowed). ``huggingface_hub`` is imported lazily, only by ``suction dataset push``.
ALLOWED = {
    "suction_data": {"suction_data", *FORMAT_LIBS, "huggingface_hub"},
    "sim_collect": {"sim_collect", "suction_data", "pybullet", "numpy", "cv2"},
    "suction_train": {"suction_train", "suction_data", "torch", "torchvision", "safetensors", "numpy", "cv2", "pyarrow"},
    "suction_loop": {*OURS - {"cli"}, "numpy", "cv2", "matplotlib"},
    "cli": {*OURS, "numpy", "typer", "rich"},
}  # fmt: skip


def imports(package: str) -> dict[str, set[str]]:
    """Top-level module names each file of ``package`` imports, wherever in the file."""
    found: dict[str, set[str]] = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        names = found.setdefault(str(path.relative_to(ROOT)), set())
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return found


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_each_package_imports_only_what_the_layout_allows(package: str) -> None:
    wrong = {
        f: sorted(n - ALLOWED[package] - set(sys.stdlib_module_names))
        for f, n in imports(package).items()
        if n - ALLOWED[package] - set(sys.stdlib_module_names)
    }
    assert not wrong, f"{package} imports outside its layout: {wrong}"


def test_the_checker_sees_imports_inside_functions() -> None:
    # A lazy import counts as much as one at the top: sim_collect must not reach torch either way.
    assert "huggingface_hub" in imports("suction_data")["suction_data/dataset/hub.py"]


def test_the_cli_starts_without_torch() -> None:
    # `suction --help` and the data commands should not pay torch's import (seconds on a small CPU).
    code = "import sys, cli.main; print(sorted({'torch', 'pybullet'} & set(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]", done.stdout
