"""Who may import whom (the README's "Layout"): checked on the source, so that a convenient
import across the layers fails here rather than in a user's install."""

from __future__ import annotations

import ast
import importlib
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
#: is always allowed). ``huggingface_hub`` is imported lazily, only by ``suction dataset push``;
#: ``ray`` lazily, only by the Ray backend of the simulation stages; ``fsspec`` lazily, only for a
#: collection's folder at a URL.
ALLOWED = {
    "suction_data": {"suction_data", *FORMAT_LIBS, "huggingface_hub"},
    "sim_collect": {"sim_collect", "suction_data", "pybullet", "numpy", "cv2", "ray", "fsspec"},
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
    assert loaded_by("cli.main", {"torch", "pybullet"}) == []


def test_the_cli_starts_without_the_builder_and_the_simulator() -> None:
    # Only the command that runs them should pay for them; the packages re-export them lazily.
    heavy = {"pyarrow.compute", "suction_data.dataset.build", "sim_collect.collector", "sim_collect.scene"}
    assert loaded_by("cli.main", heavy) == []


@pytest.mark.parametrize("package", ["sim_collect", "suction_data.dataset"])
def test_lazy_packages_export_what_they_list(package: str) -> None:
    # Each name is its module's object, whatever was imported before it (a name shared with a
    # submodule would be the module once that submodule is imported, so none may be).
    code = (
        f"import importlib, {package} as p; "
        "[importlib.import_module(f'{p.__name__}.{m}') for m in set(p._EXPORTS.values())]; "
        "wrong = [n for n in p.__all__ "
        "if getattr(p, n) is not getattr(importlib.import_module(f'{p.__name__}.{p._EXPORTS[n]}'), n)]; "
        "print(wrong, sorted(set(p._EXPORTS) ^ set(p.__all__)), set(p.__all__) <= set(dir(p)))"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[] [] True", done.stdout
    modules = {f.stem for f in (ROOT / package.replace(".", "/")).iterdir()}
    assert not modules & set(importlib.import_module(package).__all__)
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        importlib.import_module(package).nothing_here  # noqa: B018


def loaded_by(module: str, watched: set[str]) -> list[str]:
    """Which of ``watched`` a fresh interpreter has loaded after importing ``module``."""
    code = f"import sys, {module}; print(sorted(set({sorted(watched)!r}) & set(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    return ast.literal_eval(done.stdout.strip())
