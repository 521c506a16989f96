"""A folder catalog of the seen YCB objects at several masses each, so that probe labels vary the
weight under one shape: no shape then says how heavy an object is (docs/experiments/context-sgpa.md).

    .venv/bin/python benchmarks/experiments/mass_variants.py --out DIR

Writes, for each seen object, three copies of its mesh, ``NAME-light.stl``, ``NAME.stl`` and
``NAME-heavy.stl``, at half, once and twice its mass (``DIR/catalog.json``); collect with
``suction collect --objects DIR``. A folder
catalog draws each file its own colour, so the variants of one object differ in colour too.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from sim_collect.catalog import load_catalog, ycb_mesh_dir

#: File name suffix: mass factor.
VARIANTS = {"-light": 0.5, "": 1.0, "-heavy": 2.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    meshes, objects = ycb_mesh_dir(), {}
    for kind in load_catalog("seen").kinds:
        assert kind.mass_kg is not None
        for suffix, factor in VARIANTS.items():
            file = f"{kind.name}{suffix}.stl"
            shutil.copyfile(meshes / f"{kind.name}.stl", args.out / file)
            objects[file] = {"mass": round(kind.mass_kg * factor, 4)}
    (args.out / "catalog.json").write_text(json.dumps({"objects": objects}, indent=1))
    print(f"{len(objects)} objects in {args.out}")


if __name__ == "__main__":
    main()
