"""Hostile inputs: generated damaged datasets and episodes through every command that reads them.

    .venv/bin/python benchmarks/hostile_inputs.py [--random 200] [--episodes 60] [--seed 0] [--json OUT]

Builds a clean dataset of synthetic episodes, then runs through ``suction`` (in process, as the
command line does: ``cli.main.main``):

- every crafted case of ``tests/hostile.py`` (paths out of the folder, symlinks, duplicated and
  dropped entries, wrong types, missing keys, huge counts, hash mismatches, format versions),
- ``--random`` manifests with one random change (a value replaced by random JSON, a key or item
  deleted, an item duplicated),
- ``--episodes`` episode files with random bytes overwritten,

through ``dataset validate``, ``info``, ``merge``, ``filter``, ``export`` and ``build-dataset``
(episodes through ``episode info`` and ``build-dataset``). Each run is counted as one of: a
traceback (anything but a clean exit 0 or 1), a silent acceptance (exit 0 on an input that must
be refused, or a result whose rows differ from the clean input's), a write outside the command's
output folder, a clean refusal (exit 1, one ``error:`` line), or a harmless acceptance (exit 0,
the rows exactly the clean input's, or for a damaged episode a subset of its rows). Goal: 0, 0, 0.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import random
import shutil
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import pyarrow.parquet as pq
from hostile import CASES, COMMANDS, MAY_ACCEPT, VICTIM_BYTES, clean_dataset, snapshot, write_episodes
from machine import cpu_model

from cli.main import main
from suction_data.dataset import read_manifest
from suction_data.errors import SuctionError

OUTCOMES = ("traceback", "silent acceptance", "write outside", "clean refusal", "harmless acceptance")


def run(argv: list[str]) -> tuple[str, str]:
    """(``ok`` / ``refused`` / ``traceback``, stderr) of one command."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            main(argv)
        return "ok", err.getvalue()
    except SystemExit as exc:
        code = exc.code or 0
        text = err.getvalue()
        if code == 0:
            return "ok", text
        if code == 1 and text.strip().splitlines()[-1].startswith("error: "):
            return "refused", text
        return "traceback", text
    except BaseException as exc:  # a bug: what this benchmark exists to find
        return "traceback", f"{type(exc).__name__}: {exc}"


def intact(victim: Path) -> bool:
    return victim.is_file() and victim.read_bytes() == VICTIM_BYTES


def rows(ds: Path) -> dict[str, list[dict[str, Any]]] | None:
    """The dataset's rows as the toolkit reads them (None if it refuses the manifest), without
    the columns that name where a row is stored."""
    try:
        m = read_manifest(ds)
        out: dict[str, list[dict[str, Any]]] = {}
        for s in m["shards"]:
            table = pq.read_table(ds / s["path"]).to_pylist()
            out.setdefault(s["kind"], []).extend(
                {k: v for k, v in r.items() if k not in ("episode_sha256", "split")} for r in table
            )
        return {k: sorted(v, key=repr) for k, v in out.items()}
    except SuctionError:
        return None
    except Exception:  # a shard that is not Parquet, behind a manifest that passed
        return None


def mutate(manifest: Any, rng: random.Random) -> tuple[Any, str]:
    nodes: list[tuple[Any, ...]] = []

    def walk(node: Any, path: tuple[Any, ...]) -> None:
        nodes.append(path)
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, (*path, k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, (*path, i))

    walk(manifest, ())
    where = rng.choice(nodes[1:])
    parent = manifest
    for key in where[:-1]:
        parent = parent[key]
    how = rng.choice(["replace", "delete", "duplicate"])
    if how == "replace":
        parent[where[-1]] = random_json(rng, 2)
    elif how == "delete":
        del parent[where[-1]]
    elif isinstance(parent, list):
        parent.insert(where[-1], json.loads(json.dumps(parent[where[-1]])))
    else:
        parent[where[-1]] = [parent[where[-1]]] * 2
    return manifest, f"{how} {'.'.join(map(str, where))}"


def random_json(rng: random.Random, depth: int) -> Any:
    makers = [
        lambda: None,
        lambda: rng.random() < 0.5,
        lambda: rng.randint(-(2**40), 2**40),
        lambda: rng.choice([10**15, -1, 0, 2**63]),
        lambda: rng.uniform(-1e9, 1e9),
        lambda: rng.choice(["", "../x", "/etc/passwd", "x" * 5000, "sgpa/train/x.parquet", "1.3", "nan"]),
        lambda: rng.choice([float("nan"), float("inf")]),
        lambda: [random_json(rng, depth - 1) for _ in range(rng.randrange(3))],
        lambda: {rng.choice(["a", "path", "rows", "sha256"]): random_json(rng, depth - 1) for _ in range(rng.randrange(3))},
    ]
    return makers[rng.randrange(len(makers) if depth else len(makers) - 2)]()


def main_() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--random", type=int, default=200, help="manifests with one random change")
    ap.add_argument("--episodes", type=int, default=60, help="episodes with random bytes overwritten")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write the counts here")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    started = time.perf_counter()
    counts: dict[str, Counter[str]] = {}
    examples: dict[str, list[str]] = {k: [] for k in OUTCOMES[:3]}

    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        episodes = write_episodes(tmp / "episodes", n=3)
        clean = clean_dataset(tmp / "clean", episodes[:2])
        other = clean_dataset(tmp / "other", episodes[2:])
        clean_rows = rows(clean)
        filtered = tmp / "clean-filtered"
        run(COMMANDS["filter"](clean, other, filtered)[0])
        merged = tmp / "clean-merged"
        run(COMMANDS["merge"](clean, other, merged)[0])
        expected_out = {"merge": rows(merged), "filter": rows(filtered), "export": clean_rows}

        def record(variant: str, command: str, outcome: str, detail: str) -> None:
            counts.setdefault(command, Counter())[outcome] += 1
            if outcome in examples and len(examples[outcome]) < 10:
                examples[outcome].append(f"{command} on {variant}: {detail.strip()[-300:]}")

        def dataset_variant(name: str, damage: Any, must_refuse: bool) -> None:
            scratch = tmp / "scratch"
            shutil.rmtree(scratch, ignore_errors=True)
            scratch.mkdir()
            victim = scratch / "victim.txt"
            victim.write_bytes(VICTIM_BYTES)
            ds, oth = scratch / "ds", scratch / "other"
            shutil.copytree(clean, ds)
            shutil.copytree(other, oth)
            damage(ds, victim)
            readable = rows(ds)
            for command, make in COMMANDS.items():
                argv, out = make(ds, oth, scratch / f"out-{command}")
                before = snapshot(scratch, skip=(out,))
                status, err = run(argv)
                if snapshot(scratch, skip=(out,)) != before or not intact(victim):
                    record(name, command, "write outside", err)
                elif status == "traceback":
                    record(name, command, "traceback", err)
                elif status == "refused":
                    record(name, command, "clean refusal", err)
                elif must_refuse and command not in MAY_ACCEPT.get(name, ()):
                    record(name, command, "silent acceptance", "exit 0")
                elif readable != clean_rows and command not in ("info", "build-dataset"):
                    record(name, command, "silent acceptance", "exit 0 on rows that differ from the clean ones")
                elif command in expected_out and rows(out) != expected_out[command]:
                    record(name, command, "silent acceptance", "its output's rows differ from the clean output's")
                else:
                    record(name, command, "harmless acceptance", "")

        for name, case in CASES.items():
            dataset_variant(name, case, must_refuse=True)
        for i in range(args.random):
            def damage(ds: Path, victim: Path, i: int = i) -> None:
                del victim
                m, _how = mutate(json.loads((ds / "manifest.json").read_text()), random.Random(args.seed * 1_000_003 + i))
                (ds / "manifest.json").write_text(json.dumps(m))

            dataset_variant(f"random manifest {i}", damage, must_refuse=False)

        source = episodes[0]
        reference = rows(clean_dataset(tmp / "one", [source]))
        data = source.read_bytes()
        for i in range(args.episodes):
            scratch = tmp / "ep-scratch"
            shutil.rmtree(scratch, ignore_errors=True)
            scratch.mkdir()
            damaged = bytearray(data)
            for _ in range(rng.randint(1, 4)):
                damaged[rng.randrange(len(damaged))] = rng.randrange(256)
            if rng.random() < 0.3:
                damaged = damaged[: rng.randrange(len(damaged))]
            ep = scratch / "episodes" / source.name
            ep.parent.mkdir()
            ep.write_bytes(bytes(damaged))
            name = f"damaged episode {i}"
            for command, argv, out in (
                ("episode info", ["episode", "info", str(ep)], scratch / "none"),
                ("build-dataset (episode)", ["build-dataset", str(ep), "--out", str(scratch / "ds")], scratch / "ds"),
            ):
                before = snapshot(scratch, skip=(out,))
                status, err = run(argv)
                if snapshot(scratch, skip=(out,)) != before:
                    record(name, command, "write outside", err)
                elif status == "traceback":
                    record(name, command, "traceback", err)
                elif status == "refused":
                    record(name, command, "clean refusal", err)
                elif command == "episode info":
                    record(name, command, "harmless acceptance", "")
                else:
                    got = rows(out) or {}
                    subset = all(r in (reference or {}).get(k, []) for k, v in got.items() for r in v)
                    record(name, command, "harmless acceptance" if subset else "silent acceptance", "rows not in the clean episode's")

    total: Counter[str] = Counter()
    for c in counts.values():
        total.update(c)
    cpu = cpu_model()
    print(f"hostile inputs: {len(CASES)} crafted datasets, {args.random} random manifests, "
          f"{args.episodes} damaged episodes (seed {args.seed}); {sum(total.values())} command runs "
          f"in {time.perf_counter() - started:.0f} s on {cpu}\n")  # fmt: skip
    print("| command | " + " | ".join(OUTCOMES) + " |")
    print("|---|" + "---:|" * len(OUTCOMES))
    for command, c in [*sorted(counts.items()), ("all", total)]:
        print(f"| {command} | " + " | ".join(str(c[o]) for o in OUTCOMES) + " |")
    for outcome, lines in examples.items():
        for line in lines:
            print(f"\n{outcome}: {line}")
    if args.json:
        args.json.write_text(json.dumps({"cpu": cpu, "seed": args.seed, "counts": {k: dict(v) for k, v in counts.items()}}, indent=2))


if __name__ == "__main__":
    main_()
